// Writing the tools' --json outputs: nlohmann::ordered_json documents (keys in the order they are set).
#pragma once

#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {

/// Write a document to a file, indented by 2, with a final newline (NaN and inf come out as null);
/// IoError naming the file if that fails.
inline void write_json_file(const std::string& path, const nlohmann::ordered_json& j) {
  std::ofstream out(path);
  out << j.dump(2) << "\n";
  if (!out) throw IoError(path, "cannot write JSON");
}

}  // namespace sulvio::tools
