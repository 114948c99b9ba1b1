#pragma once
#include <stdexcept>
#include <string>

namespace billetmark::scenarios {

/// A configuration file that cannot be used: the message names the file, the line and the key.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace billetmark::scenarios
