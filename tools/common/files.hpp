// Small file and shell helpers shared by the CLI's commands.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>

#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {

/// Write a file atomically: into NAME.tmp, then renamed (a reader never sees half of it).
inline void write_atomic(const std::filesystem::path& p, const std::string& text) {
  const std::filesystem::path tmp = p.string() + ".tmp";
  {
    std::ofstream out(tmp);
    out << text;
    if (!out) throw IoError(tmp, "cannot write");
  }
  std::filesystem::rename(tmp, p);
}

/// s as one single-quoted POSIX shell word.
inline std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace sulvio::tools
