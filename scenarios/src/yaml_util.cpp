#include "yaml_util.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

namespace billetmark::scenarios::detail {

namespace {
std::string join(const std::string& path, const std::string& key) {
  return path.empty() ? key : path + "." + key;
}
}  // namespace

Doc Doc::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open the file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse(ss.str(), path);
}

Doc Doc::parse(const std::string& text, const std::string& origin) {
  Doc d;
  d.origin_ = origin;
  try {
    d.root_ = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(origin + ":" + std::to_string(e.mark.line + 1) + ": not valid YAML: " +
                      e.msg);
  }
  if (!d.root_.IsMap()) throw ConfigError(origin + ": expected a YAML mapping at the top level");
  return d;
}

void Doc::error(const YAML::Node& node, const std::string& key, const std::string& what) const {
  const int line = node.IsDefined() ? node.Mark().line + 1 : 0;
  throw ConfigError(origin_ + (line > 0 ? ":" + std::to_string(line) : std::string()) + ": " +
                    key + ": " + what);
}

void Doc::onlyKeys(const YAML::Node& map, const std::string& path,
                   std::initializer_list<const char*> allowed) const {
  onlyKeys(map, path, std::vector<std::string>(allowed.begin(), allowed.end()));
}

void Doc::onlyKeys(const YAML::Node& map, const std::string& path,
                   const std::vector<std::string>& allowed) const {
  for (const auto& kv : map) {
    const std::string key = kv.first.as<std::string>();
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
      error(kv.first, join(path, key), "unknown key");
  }
}

const YAML::Node& Doc::requireMap(const YAML::Node& node, const std::string& path) const {
  if (!node.IsMap()) error(node, path, "expected a mapping");
  return node;
}

double Doc::number(const YAML::Node& map, const std::string& path, const char* key) const {
  const YAML::Node n = map[key];
  if (!n.IsDefined()) error(map, join(path, key), "missing");
  double v = 0.0;
  try {
    if (!n.IsScalar()) throw YAML::Exception(n.Mark(), "not a scalar");
    v = n.as<double>();
  } catch (const YAML::Exception&) {
    error(n, join(path, key), "expected a number");
  }
  if (!std::isfinite(v)) error(n, join(path, key), "must be finite");
  return v;
}

double Doc::number(const YAML::Node& map, const std::string& path, const char* key,
                   double fallback) const {
  return map[key].IsDefined() ? number(map, path, key) : fallback;
}

int Doc::integer(const YAML::Node& map, const std::string& path, const char* key,
                 int fallback) const {
  const YAML::Node n = map[key];
  if (!n.IsDefined()) return fallback;
  try {
    if (!n.IsScalar()) throw YAML::Exception(n.Mark(), "not a scalar");
    return n.as<int>();
  } catch (const YAML::Exception&) {
    error(n, join(path, key), "expected an integer");
  }
}

std::string Doc::text(const YAML::Node& map, const std::string& path, const char* key,
                      const std::string& fallback) const {
  const YAML::Node n = map[key];
  if (!n.IsDefined()) return fallback;
  if (!n.IsScalar()) error(n, join(path, key), "expected a string");
  return n.as<std::string>();
}

std::vector<double> Doc::numbers(const YAML::Node& map, const std::string& path, const char* key,
                                 std::size_t count) const {
  const YAML::Node n = map[key];
  if (!n.IsDefined()) error(map, join(path, key), "missing");
  if (!n.IsSequence() || (count > 0 && n.size() != count))
    error(n, join(path, key), "expected a list of " + std::to_string(count) + " numbers");
  std::vector<double> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    double v = 0.0;
    try {
      v = n[i].as<double>();
    } catch (const YAML::Exception&) {
      error(n[i], join(path, key) + "[" + std::to_string(i) + "]", "expected a number");
    }
    if (!std::isfinite(v)) error(n[i], join(path, key), "must be finite");
    out.push_back(v);
  }
  return out;
}

}  // namespace billetmark::scenarios::detail
