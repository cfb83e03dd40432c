// The estimator's YAML config: every EstimatorOptions field under its section (frontend, imu, init,
// keyframe, tracking, mapping, learner, deterministic). data/config/euroc.yaml lists them all with the
// defaults. Reading refuses an unknown key and a value of the wrong type with the file, the line and
// the key's full name; the options are then validated (EstimatorOptions::is_valid).
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "sulvio/estimator/options.hpp"

namespace sulvio::tools {

/// Read a config file over the defaults (keys not given keep their default). Throws IoError.
estimator::EstimatorOptions load_config(const std::filesystem::path& path);
/// Parse config text (name is used in error messages).
estimator::EstimatorOptions parse_config(const std::string& text, const std::filesystem::path& name);
/// The complete config as YAML, every key; learner_options replaces the learner's options map (the
/// options in effect, defaults included) when given.
std::string config_to_yaml(const estimator::EstimatorOptions& o, const std::map<std::string, std::string>* learner_options = nullptr);

}  // namespace sulvio::tools
