#pragma once
// A backend's settings from the site file (strings as written), read with their names in the
// errors, and refused when one is not known to the backend.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace billetmark::hal::detail {

class Settings {
 public:
  explicit Settings(const std::map<std::string, std::string>& values) : values_(values) {}

  /// Why the settings cannot be used ("" when they can): every problem met, joined by "; ".
  const std::string& error() const { return error_; }
  bool ok() const { return error_.empty(); }

  std::optional<std::string> text(const std::string& key) {
    used_.push_back(key);
    const auto it = values_.find(key);
    if (it == values_.end()) return std::nullopt;
    return it->second;
  }
  std::string requiredText(const std::string& key) {
    auto v = text(key);
    if (!v) fail(key + ": missing (required)");
    return v.value_or("");
  }
  std::string text(const std::string& key, const std::string& fallback) { return text(key).value_or(fallback); }
  /// One of `options` (the first is the default); another value is refused with the options.
  std::string choice(const std::string& key, const std::vector<std::string>& options) {
    const std::string v = text(key, options.front());
    for (const auto& o : options)
      if (v == o) return v;
    std::string list;
    for (std::size_t i = 0; i < options.size(); ++i)
      list += (i == 0 ? "" : i + 1 == options.size() ? " or " : ", ") + options[i];
    fail(key + ": '" + v + "' is not " + list);
    return options.front();
  }

  std::optional<double> number(const std::string& key, double lo, double hi) {
    const auto v = text(key);
    if (!v) return std::nullopt;
    char* end = nullptr;
    const double x = std::strtod(v->c_str(), &end);
    if (end == v->c_str() || *end != '\0' || !std::isfinite(x)) {
      fail(key + ": '" + *v + "' is not a number");
      return std::nullopt;
    }
    if (x < lo || x > hi) {
      fail(key + ": " + *v + " is out of range [" + fmt(lo) + ", " + fmt(hi) + "]");
      return std::nullopt;
    }
    return x;
  }
  double number(const std::string& key, double lo, double hi, double fallback) {
    return number(key, lo, hi).value_or(fallback);
  }
  double requiredNumber(const std::string& key, double lo, double hi) {
    if (!values_.count(key)) {
      used_.push_back(key);
      fail(key + ": missing (required)");
      return lo;
    }
    return number(key, lo, hi).value_or(lo);
  }
  int integer(const std::string& key, int lo, int hi, int fallback) {
    const auto x = number(key, lo, hi);
    if (x && *x != std::floor(*x)) fail(key + ": " + fmt(*x) + " is not a whole number");
    return x ? static_cast<int>(*x) : fallback;
  }
  int requiredInteger(const std::string& key, int lo, int hi) {
    if (!values_.count(key)) {
      used_.push_back(key);
      fail(key + ": missing (required)");
      return lo;
    }
    return integer(key, lo, hi, lo);
  }
  /// Keys that start with `prefix`, the prefix taken off.
  std::vector<std::string> withPrefix(const std::string& prefix) {
    std::vector<std::string> out;
    for (const auto& [k, v] : values_) {
      if (k.rfind(prefix, 0) == 0 && k.size() > prefix.size()) {
        out.push_back(k.substr(prefix.size()));
        used_.push_back(k);
      }
    }
    return out;
  }
  /// Refuses every setting not read so far (a misspelt key must not be ignored).
  void refuseUnknown(const std::string& backend) {
    for (const auto& [k, v] : values_) {
      bool known = false;
      for (const auto& u : used_) known = known || u == k;
      if (!known) fail("unknown setting '" + k + "' for the " + backend + " backend");
    }
  }
  void fail(const std::string& why) { error_ += (error_.empty() ? "" : "; ") + why; }

 private:
  static std::string fmt(double x) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", x);
    return b;
  }
  const std::map<std::string, std::string>& values_;
  std::vector<std::string> used_;
  std::string error_;
};

}  // namespace billetmark::hal::detail
