#pragma once
// A calibration found in the twin, as bytes: from the worker process that ran it to the one
// that forks the trials' workers (process_pool.hpp). Every double to the bit. A field added to
// CalibrationOutcome goes into both functions (and into CalibrationCodec's test).

#include <string>

#include "trial.hpp"

namespace billetmark::app {

std::string encodeCalibration(const CalibrationOutcome& c);
/// Throws std::runtime_error on a message that is truncated or too long.
CalibrationOutcome decodeCalibration(const std::string& bytes);

}  // namespace billetmark::app
