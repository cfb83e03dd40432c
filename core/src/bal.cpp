#include "sulvio/core/bal.hpp"

#include <algorithm>

#include "csv.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {

namespace {
/// Token stream over the data lines of a file, keeping the line number of the current token.
class Tokens {
 public:
  explicit Tokens(const std::filesystem::path& p) : r_(p) {}
  std::string_view next(const char* what) {
    while (i_ >= tokens_.size()) {
      std::string_view line;
      if (!r_.next(&line)) {
        throw IoError(r_.path(), r_.line_number(), std::string("unexpected end of file: expected ") + what);
      }
      tokens_ = r_.split(line, " \t", true);
      i_ = 0;
    }
    return tokens_[i_++];
  }
  const csv::LineReader& reader() const { return r_; }
  /// True when no token is left in the file (reads ahead past blank and comment lines).
  bool at_end() {
    while (i_ >= tokens_.size()) {
      std::string_view line;
      if (!r_.next(&line)) return true;
      tokens_ = r_.split(line, " \t", true);
      i_ = 0;
    }
    return false;
  }
  /// Remaining tokens on the line of the last token.
  bool line_has_more() const { return i_ < tokens_.size(); }

 private:
  csv::LineReader r_;
  std::vector<std::string_view> tokens_;
  std::size_t i_ = 0;
};
}  // namespace

BalProblem read_bal(const std::filesystem::path& path) {
  Tokens t(path);
  const auto& r = t.reader();
  BalProblem p;
  const int64_t nc = r.to_int64(t.next("the header 'cameras points observations'"), "number of cameras");
  const int64_t np = r.to_int64(t.next("the number of points"), "number of points");
  const int64_t no = r.to_int64(t.next("the number of observations"), "number of observations");
  if (nc <= 0 || np <= 0 || no <= 0 || nc > 10'000'000 || np > 100'000'000 || no > 1'000'000'000) {
    r.fail("implausible header: " + std::to_string(nc) + " cameras, " + std::to_string(np) + " points, " +
           std::to_string(no) + " observations");
  }
  p.num_cameras = static_cast<int>(nc);
  p.num_points = static_cast<int>(np);
  // Grow as the file delivers: a corrupt header must not allocate gigabytes before the error.
  p.observations.reserve(static_cast<std::size_t>(std::min<int64_t>(no, 1'000'000)));
  for (int64_t k = 0; k < no; ++k) {
    BalObservation o;
    const int64_t c = r.to_int64(t.next("an observation 'camera point x y'"), "camera index");
    const int64_t q = r.to_int64(t.next("the point index of an observation"), "point index");
    if (c < 0 || c >= nc) r.fail("camera index " + std::to_string(c) + " out of range [0, " + std::to_string(nc) + ")");
    if (q < 0 || q >= np) r.fail("point index " + std::to_string(q) + " out of range [0, " + std::to_string(np) + ")");
    o.camera = static_cast<int>(c);
    o.point = static_cast<int>(q);
    o.uv.x() = r.to_double(t.next("the x coordinate of an observation"), "x");
    o.uv.y() = r.to_double(t.next("the y coordinate of an observation"), "y");
    if (t.line_has_more()) r.fail("observation line has more than 4 fields");
    p.observations.push_back(o);
  }
  auto read_block = [&](std::vector<double>* out, int64_t n, const char* what) {
    out->reserve(static_cast<std::size_t>(std::min<int64_t>(n, 10'000'000)));
    for (int64_t i = 0; i < n; ++i) {
      if (t.at_end()) {
        r.fail(std::string("unexpected end of file: expected ") + what + " " + std::to_string(i) + " of " + std::to_string(n));
      }
      out->push_back(r.to_double(t.next(what), what));
    }
  };
  read_block(&p.cameras, 9 * nc, "camera parameter");
  read_block(&p.points, 3 * np, "point coordinate");
  if (!t.at_end()) r.fail("trailing data after the last point coordinate");
  return p;
}

}  // namespace sulvio
