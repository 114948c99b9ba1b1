#pragma once
#include <stdexcept>

namespace billetmark::app {

/// A failure the user can act on: main prints its message as one line on stderr and exits 1.
class CliError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace billetmark::app
