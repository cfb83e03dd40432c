#include "csv.hpp"

#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "sulvio/core/io_error.hpp"

namespace sulvio::csv {

namespace {
std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}
}  // namespace

LineReader::LineReader(const std::filesystem::path& path) : path_(path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw IoError(path, "file not found");
  if (std::filesystem::is_directory(path, ec)) throw IoError(path, "is a directory, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, "cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  text_ = ss.str();
  if (text_.rfind("\xEF\xBB\xBF", 0) == 0) pos_ = 3;
}

bool LineReader::next(std::string_view* line) {
  while (pos_ < text_.size()) {
    const std::size_t end = std::min(text_.find('\n', pos_), text_.size());
    std::string_view raw(text_.data() + pos_, end - pos_);
    pos_ = end + 1;
    ++line_no_;
    raw = trim(raw);
    if (raw.empty()) continue;
    if (raw.front() == '#' || raw.front() == '%') {
      if (header_.empty()) header_ = std::string(raw);
      continue;
    }
    *line = raw;
    return true;
  }
  return false;
}

void LineReader::fail(const std::string& message) const { throw IoError(path_, line_no_, message); }

std::vector<std::string_view> LineReader::split(std::string_view line, std::string_view delims, bool collapse) const {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t p = line.find_first_of(delims, start);
    const std::string_view f = trim(line.substr(start, p == std::string_view::npos ? std::string_view::npos : p - start));
    if (!(collapse && f.empty())) out.push_back(f);
    if (p == std::string_view::npos) break;
    start = p + 1;
  }
  return out;
}

int64_t LineReader::to_int64(std::string_view field, const char* what) const {
  int64_t v = 0;
  const auto [ptr, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
  if (ec != std::errc() || ptr != field.data() + field.size()) {
    fail(std::string("malformed ") + what + " '" + std::string(field) + "' (expected an integer)");
  }
  return v;
}

int64_t LineReader::to_ns(std::string_view field, const char* what) const {
  const std::size_t dot = field.find('.');
  if (dot == std::string_view::npos) return to_int64(field, what);
  const std::string_view frac = field.substr(dot + 1);
  if (frac.find_first_not_of("0123456789") != std::string_view::npos) {
    fail(std::string("malformed ") + what + " '" + std::string(field) + "'");
  }
  const int64_t whole = to_int64(field.substr(0, dot), what);
  const bool negative = !field.empty() && field.front() == '-';
  return whole + (!frac.empty() && frac[0] >= '5' ? (negative ? -1 : 1) : 0);
}

double LineReader::to_double(std::string_view field, const char* what) const {
  double v = 0.0;
  const char* b = field.data();
  const char* e = field.data() + field.size();
  if (b != e && *b == '+') ++b;
  const auto [ptr, ec] = std::from_chars(b, e, v);
  if (ec == std::errc::result_out_of_range) fail(std::string(what) + " '" + std::string(field) + "' is out of range");
  if (ec != std::errc() || ptr != e) fail(std::string("malformed ") + what + " '" + std::string(field) + "'");
  if (!std::isfinite(v)) fail(std::string(what) + " is " + std::string(field) + " (NaN or inf)");
  return v;
}

int64_t LineReader::seconds_to_ns(std::string_view field, const char* what) const {
  // [-]digits[.digits][e/E exponent]: the exponent form falls back to a double.
  if (field.find_first_of("eE") != std::string_view::npos) {
    const double s = to_double(field, what);
    if (std::abs(s) > 9.2e9) fail(std::string(what) + " out of range");
    return static_cast<int64_t>(std::llround(s * 1e9));
  }
  bool neg = false;
  std::string_view f = field;
  if (!f.empty() && (f.front() == '-' || f.front() == '+')) {
    neg = f.front() == '-';
    f.remove_prefix(1);
  }
  const std::size_t dot = f.find('.');
  const std::string_view ip = f.substr(0, dot);
  std::string_view fp = dot == std::string_view::npos ? std::string_view() : f.substr(dot + 1);
  if ((ip.empty() && fp.empty()) || ip.find_first_not_of("0123456789") != std::string_view::npos ||
      fp.find_first_not_of("0123456789") != std::string_view::npos) {
    if (field == "nan" || field == "NaN" || field == "inf" || field == "-inf") fail(std::string(what) + " is " + std::string(field));
    fail(std::string("malformed ") + what + " '" + std::string(field) + "'");
  }
  int64_t sec = 0;
  if (!ip.empty()) {
    const auto [ptr, ec] = std::from_chars(ip.data(), ip.data() + ip.size(), sec);
    if (ec != std::errc() || sec > 9'000'000'000LL) fail(std::string(what) + " out of range");
  }
  int64_t frac = 0;
  int digits = 0;
  for (char c : fp) {
    if (digits == 9) break;  // below 1 ns: truncated
    frac = frac * 10 + (c - '0');
    ++digits;
  }
  for (; digits < 9; ++digits) frac *= 10;
  // Round half up on the 10th digit.
  if (fp.size() > 9 && fp[9] >= '5') ++frac;
  const int64_t ns = sec * 1'000'000'000LL + frac;
  return neg ? -ns : ns;
}

void MonotonicCheck::operator()(int64_t t_ns, const LineReader& reader) {
  if (!first_) {
    if (t_ns == last_) {
      reader.fail("duplicate timestamp " + std::to_string(t_ns) + " (also on line " + std::to_string(last_line_) + ")");
    }
    if (t_ns < last_) {
      reader.fail("timestamp " + std::to_string(t_ns) + " goes backwards (line " + std::to_string(last_line_) +
                  " has " + std::to_string(last_) + ")");
    }
  }
  first_ = false;
  last_ = t_ns;
  last_line_ = reader.line_number();
}

}  // namespace sulvio::csv
