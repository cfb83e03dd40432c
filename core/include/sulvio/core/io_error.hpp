// Errors at I/O boundaries: every message names the file and, where there is one, the line.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace sulvio {

/// Bad input read from disk. what() is "path:line: message" (or "path: message" when line is 0), the
/// form compilers use, so editors and terminals can jump to it.
class IoError : public std::runtime_error {
 public:
  IoError(const std::filesystem::path& file, std::size_t line, const std::string& message)
      : std::runtime_error(format(file, line, message)), file_(file), line_(line), message_(message) {}
  IoError(const std::filesystem::path& file, const std::string& message) : IoError(file, 0, message) {}

  const std::filesystem::path& file() const { return file_; }
  /// 1-based line number, 0 when the error concerns the whole file.
  std::size_t line() const { return line_; }
  const std::string& message() const { return message_; }

  static std::string format(const std::filesystem::path& file, std::size_t line, const std::string& message) {
    std::string out = file.string();
    if (line > 0) {
      out += ':';
      out += std::to_string(line);
    }
    out += ": ";
    out += message;
    return out;
  }

 private:
  std::filesystem::path file_;
  std::size_t line_;
  std::string message_;
};

}  // namespace sulvio
