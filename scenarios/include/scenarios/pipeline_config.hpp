#pragma once
// Site tuning of the relocalization pipeline from YAML: every field of FaceExtractionConfig and
// ProjectionConfig under `face_extraction:` and `projection:`, with units in the key names (mm,
// deg). Keys left out keep their defaults; unknown keys and wrong types are refused.

#include <string>

#include "pipeline/face_extraction.hpp"
#include "pipeline/projection.hpp"
#include "scenarios/config_error.hpp"

namespace billetmark::scenarios {

struct RelocalizationConfig {
  pipeline::FaceExtractionMethod method = pipeline::FaceExtractionMethod::kFast;
  pipeline::FaceExtractionConfig face_extraction;
  pipeline::ProjectionConfig projection;
};

/// Loads a relocalization config file. Throws ConfigError naming file, line and key path.
RelocalizationConfig loadRelocalizationConfig(const std::string& path);

/// Same, from YAML text (`origin` names it in errors).
RelocalizationConfig parseRelocalizationConfig(const std::string& yaml, const std::string& origin);

/// The defaults as a YAML document (what `billetmark locate --print-config` shows).
std::string defaultRelocalizationConfigYaml();

}  // namespace billetmark::scenarios
