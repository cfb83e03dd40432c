// Shared by the libFuzzer targets: the input goes to a file (every parser reads paths, as users give
// them), the parser runs, and the only acceptable failure is an exception (a clear error). A crash,
// an abort (contract assertion), a sanitizer report or a hang is a finding.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>

namespace sulvio::fuzz {

/// A per-process scratch folder in /dev/shm (or /tmp).
inline const std::filesystem::path& scratch() {
  static const std::filesystem::path dir = [] {
    std::filesystem::path base = std::filesystem::exists("/dev/shm") ? "/dev/shm" : "/tmp";
    std::filesystem::path d = base / ("sulvio_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

inline std::filesystem::path write_input(const std::string& name, const uint8_t* data, size_t size) {
  const std::filesystem::path p = scratch() / name;
  std::filesystem::create_directories(p.parent_path());
  std::FILE* f = std::fopen(p.c_str(), "wb");
  if (size) std::fwrite(data, 1, size, f);
  std::fclose(f);
  return p;
}

template <class F>
void expect_clean(F&& parse) {
  try {
    parse();
  } catch (const std::exception&) {
    // A clear error is the right answer to a bad file.
  }
}

}  // namespace sulvio::fuzz
