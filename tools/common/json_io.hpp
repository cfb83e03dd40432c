// Writing the tools' --json outputs: nlohmann::ordered_json documents (keys in the order they are set).
#pragma once

#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {

/// The text of a document, indented by 2, with a final newline (NaN and inf come out as null). A
/// string that is not valid UTF-8 (a file name in another encoding) is written with U+FFFD in place
/// of the bad bytes rather than throwing, so that a run never loses its summary over a path.
inline std::string json_text(const nlohmann::ordered_json& j) { return j.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) + "\n"; }

/// Write a document to a file (json_text); IoError naming the file if that fails.
inline void write_json_file(const std::string& path, const nlohmann::ordered_json& j) {
  std::ofstream out(path);
  out << json_text(j);
  if (!out) throw IoError(path, "cannot write JSON");
}

}  // namespace sulvio::tools
