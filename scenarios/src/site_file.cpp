#include "scenarios/site_file.hpp"

#include <fstream>
#include <sstream>

#include "yaml_util.hpp"

namespace billetmark::scenarios {

namespace {

std::string scalar(const detail::Doc& doc, const YAML::Node& n, const std::string& key) {
  if (!n.IsScalar()) doc.error(n, key, "expected a scalar");
  const std::string v = n.as<std::string>();
  if (v.empty()) doc.error(n, key, "must not be empty");
  return v;
}

hal::SiteConfig fromDoc(const detail::Doc& doc, const std::string& origin) {
  hal::SiteConfig site;
  site.origin = origin;
  const YAML::Node& root = doc.root();
  doc.onlyKeys(root, "", {"site", "clock", "devices"});
  if (root["site"].IsDefined()) site.name = scalar(doc, root["site"], "site");
  if (root["clock"].IsDefined()) site.clock = scalar(doc, root["clock"], "clock");
  const YAML::Node devices = root["devices"];
  if (!devices.IsDefined()) return site;
  doc.requireMap(devices, "devices");
  for (const auto& kv : devices) {
    const std::string role_name = kv.first.as<std::string>();
    const std::string key = "devices." + role_name;
    hal::Role role;
    if (!hal::parseRole(role_name, role)) {
      doc.error(kv.first, key, "unknown device (camera_a, camera_b, camera3d, e1, e2, manipulator, io)");
    }
    hal::DeviceChoice c;
    c.where = origin + ":" + std::to_string(kv.first.Mark().line + 1);
    if (kv.second.IsScalar()) {
      c.backend = scalar(doc, kv.second, key);
    } else if (kv.second.IsMap()) {
      if (!kv.second["backend"].IsDefined()) doc.error(kv.second, key + ".backend", "missing");
      for (const auto& s : kv.second) {
        const std::string k = s.first.as<std::string>();
        const std::string v = scalar(doc, s.second, key + "." + k);
        if (k == "backend") {
          c.backend = v;
        } else {
          c.settings[k] = v;
        }
      }
    } else {
      doc.error(kv.second, key, "expected a backend name or a mapping with backend:");
    }
    site.devices[role] = std::move(c);
  }
  return site;
}

}  // namespace

hal::SiteConfig loadSiteFile(const std::string& path) { return fromDoc(detail::Doc::load(path), path); }

hal::SiteConfig parseSiteFile(const std::string& yaml, const std::string& origin) {
  return fromDoc(detail::Doc::parse(yaml, origin), origin);
}

}  // namespace billetmark::scenarios
