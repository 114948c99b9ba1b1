#pragma once
// Checked access to YAML nodes: every error names the file, the line and the key path.

#include <yaml-cpp/yaml.h>

#include <initializer_list>
#include <string>
#include <vector>

#include "scenarios/config_error.hpp"

namespace billetmark::scenarios::detail {

class Doc {
 public:
  /// Parses a file; a missing or malformed file is a ConfigError.
  static Doc load(const std::string& path);
  static Doc parse(const std::string& text, const std::string& origin);

  const YAML::Node& root() const { return root_; }
  [[noreturn]] void error(const YAML::Node& node, const std::string& key,
                          const std::string& what) const;

  /// The map's keys must all be in `allowed`.
  void onlyKeys(const YAML::Node& map, const std::string& path,
                std::initializer_list<const char*> allowed) const;
  void onlyKeys(const YAML::Node& map, const std::string& path,
                const std::vector<std::string>& allowed) const;
  const YAML::Node& requireMap(const YAML::Node& node, const std::string& path) const;

  double number(const YAML::Node& map, const std::string& path, const char* key) const;
  double number(const YAML::Node& map, const std::string& path, const char* key,
                double fallback) const;
  int integer(const YAML::Node& map, const std::string& path, const char* key, int fallback) const;
  std::string text(const YAML::Node& map, const std::string& path, const char* key,
                   const std::string& fallback) const;
  std::vector<double> numbers(const YAML::Node& map, const std::string& path, const char* key,
                              std::size_t count) const;

 private:
  std::string origin_;
  YAML::Node root_;
};

}  // namespace billetmark::scenarios::detail
