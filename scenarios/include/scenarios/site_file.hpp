#pragma once
// Site files: which backend drives each device of the line, and with what settings.
//
//   site: plant-line-2
//   clock: steady                 # sim (the twin's virtual time, the default) or steady
//   devices:
//     camera_a: sim               # a backend by name ...
//     camera3d:                   # ... or a backend with its settings (scalars, as written)
//       backend: aravis
//       address: 192.168.10.21
//
// A device not listed is `sim`. Whether a backend exists is the registry's to say (hal/
// registry.hpp), with this file's line in the message.

#include <string>

#include "hal/registry.hpp"

namespace billetmark::scenarios {

hal::SiteConfig loadSiteFile(const std::string& path);
hal::SiteConfig parseSiteFile(const std::string& yaml, const std::string& origin);

}  // namespace billetmark::scenarios
