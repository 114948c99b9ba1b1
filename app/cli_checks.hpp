#pragma once
// Checks for numeric command-line options that say what is wanted in words. (CLI11's own
// PositiveNumber and NonNegativeNumber print the whole range of a double.)

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdlib>
#include <string>

namespace billetmark::app {

/// A finite number above 0, or from 0 on when `zero_allowed`.
inline CLI::Validator numberFrom0(bool zero_allowed) {
  return CLI::Validator(
      [zero_allowed](std::string& s) -> std::string {
        char* end = nullptr;
        const double v = std::strtod(s.c_str(), &end);
        const bool number = !s.empty() && end == s.c_str() + s.size() && std::isfinite(v);
        if (number && (zero_allowed ? v >= 0.0 : v > 0.0)) return "";
        return std::string("must be a number ") + (zero_allowed ? "of 0 or more" : "above 0") + ", not '" + s + "'";
      },
      zero_allowed ? "NONNEGATIVE" : "POSITIVE");
}

}  // namespace billetmark::app
