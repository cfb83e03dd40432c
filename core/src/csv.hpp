// Internal: a strict line/field reader for the EuRoC and TUM text formats. Every parse error becomes
// an IoError that names the file and the 1-based line.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace sulvio::csv {

/// Reads a whole text file and hands out its data lines, skipping blank lines and comment lines that
/// start with '#' (csv headers) or '%' (OpenCV's "%YAML:1.0").
/// Handles '\n' and '\r\n' endings and a UTF-8 byte-order mark.
class LineReader {
 public:
  explicit LineReader(const std::filesystem::path& path);
  /// Next data line (trimmed); false at end of file.
  bool next(std::string_view* line);
  /// 1-based number of the line last returned.
  std::size_t line_number() const { return line_no_; }
  const std::filesystem::path& path() const { return path_; }
  /// The first comment line of the file, if any ("" otherwise), e.g. a csv header.
  const std::string& header() const { return header_; }

  /// Throw an IoError at the current line.
  [[noreturn]] void fail(const std::string& message) const;

  /// Split a line at any of the delimiters, trimming spaces around each field. With
  /// collapse = true runs of delimiters count as one (whitespace-separated formats).
  std::vector<std::string_view> split(std::string_view line, std::string_view delims, bool collapse) const;
  /// Parse a field; throws at the current line on malformed, NaN or infinite values.
  int64_t to_int64(std::string_view field, const char* what) const;
  /// Integer nanoseconds, also accepting a decimal fraction of a nanosecond ("1403715274312143104.000",
  /// as ORB-SLAM3's evaluation files write them), rounded to the nearest ns.
  int64_t to_ns(std::string_view field, const char* what) const;
  double to_double(std::string_view field, const char* what) const;
  /// Parse decimal seconds ("1403715273.262142976") exactly into integer nanoseconds, without going
  /// through a double (a double keeps only ~0.2 us at 1.4e9 s).
  int64_t seconds_to_ns(std::string_view field, const char* what) const;

 private:
  std::filesystem::path path_;
  std::string text_;
  std::size_t pos_ = 0;
  std::size_t line_no_ = 0;
  std::string header_;
};

/// Checks strictly increasing timestamps, with messages "duplicate timestamp" / "timestamp goes
/// backwards". Call once per row, in file order.
class MonotonicCheck {
 public:
  void operator()(int64_t t_ns, const LineReader& reader);

 private:
  bool first_ = true;
  int64_t last_ = 0;
  std::size_t last_line_ = 0;
};

}  // namespace sulvio::csv
