#include "sulvio/frontend/image_stream.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <zlib.h>

#include <cstdio>
#include <stdexcept>

#include "sulvio/core/assert.hpp"
#include "png_decoder.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {

GrayImage load_gray_image(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw IoError(path, "image not found");
  // 8-bit greyscale PNG (EuRoC's, the simulator's): the fast decoder; anything else through OpenCV.
  if (path.extension() == ".png" || path.extension() == ".PNG") {
    thread_local std::vector<std::uint8_t> bytes;  // reused: see png_decoder.cpp
    if (std::FILE* f = std::fopen(path.c_str(), "rb")) {
      std::fseek(f, 0, SEEK_END);
      const long n = std::ftell(f);
      std::fseek(f, 0, SEEK_SET);
      bytes.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
      const bool ok = n > 0 && std::fread(bytes.data(), 1, bytes.size(), f) == bytes.size();
      std::fclose(f);
      if (!ok) throw IoError(path, n == 0 ? "empty image file" : "cannot read image file");
    } else {
      throw IoError(path, "cannot open image file");
    }
    GrayImage g;
    std::string why;
    switch (detail::decode_gray8_png(bytes, &g, &why)) {
      case detail::PngDecode::kOk: return g;
      case detail::PngDecode::kCorrupt: throw IoError(path, "cannot decode image: corrupt PNG (" + why + ")");
      case detail::PngDecode::kUnsupported: break;
    }
  }
  cv::Mat m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (m.empty()) throw IoError(path, "cannot decode image (corrupt or unsupported format)");
  if (m.depth() != CV_8U) throw IoError(path, "image is not 8-bit (depth code " + std::to_string(m.depth()) + ")");
  if (m.channels() == 3) {
    cv::cvtColor(m, m, cv::COLOR_BGR2GRAY);
  } else if (m.channels() == 4) {
    cv::cvtColor(m, m, cv::COLOR_BGRA2GRAY);
  } else if (m.channels() != 1) {
    throw IoError(path, "image has " + std::to_string(m.channels()) + " channels");
  }
  GrayImage g;
  g.width = m.cols;
  g.height = m.rows;
  g.pixels.resize(static_cast<std::size_t>(m.cols) * static_cast<std::size_t>(m.rows));
  for (int y = 0; y < m.rows; ++y) {
    const std::uint8_t* row = m.ptr<std::uint8_t>(y);
    std::copy(row, row + m.cols, g.pixels.begin() + static_cast<std::ptrdiff_t>(y) * m.cols);
  }
  return g;
}

namespace {

void put_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<std::uint8_t>(v >> s));
}

// One PNG chunk: length, type, data, CRC-32 over type and data (PNG specification, section 5.3).
void put_chunk(std::vector<std::uint8_t>& out, const char type[4], const std::uint8_t* data, std::size_t n) {
  put_u32(out, static_cast<std::uint32_t>(n));
  const std::size_t at = out.size();
  out.insert(out.end(), type, type + 4);
  if (n) out.insert(out.end(), data, data + n);
  const uLong crc = crc32(0L, out.data() + at, static_cast<uInt>(n + 4));
  put_u32(out, static_cast<std::uint32_t>(crc));
}

}  // namespace

std::vector<std::uint8_t> encode_gray_png(const GrayImage& image, int compression) {
  SULVIO_ASSERT(!image.empty() && image.pixels.size() == static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height),
                "image size does not match its pixels");
  SULVIO_ASSERT(compression >= 0 && compression <= 9, "PNG compression level must be 0..9");
  // Every row uses the Up filter (difference to the row above) and zlib codes it Huffman-only: on
  // sensor images, whose noise defeats LZ77 matching, this is about 3x faster than OpenCV's default
  // encoder (adaptive filters, default strategy) and gives smaller files.
  const std::size_t w = static_cast<std::size_t>(image.width), h = static_cast<std::size_t>(image.height);
  std::vector<std::uint8_t> filtered((w + 1) * h);
  for (std::size_t y = 0; y < h; ++y) {
    std::uint8_t* dst = &filtered[y * (w + 1)];
    const std::uint8_t* row = &image.pixels[y * w];
    dst[0] = y == 0 ? 0 : 2;
    if (y == 0) std::copy(row, row + w, dst + 1);
    else {
      const std::uint8_t* above = row - w;
      for (std::size_t x = 0; x < w; ++x) dst[1 + x] = static_cast<std::uint8_t>(row[x] - above[x]);
    }
  }
  z_stream z{};
  if (deflateInit2(&z, compression, Z_DEFLATED, 15, 8, Z_HUFFMAN_ONLY) != Z_OK) throw std::runtime_error("zlib deflateInit2 failed");
  std::vector<std::uint8_t> idat(deflateBound(&z, static_cast<uLong>(filtered.size())));
  z.next_in = filtered.data();
  z.avail_in = static_cast<uInt>(filtered.size());
  z.next_out = idat.data();
  z.avail_out = static_cast<uInt>(idat.size());
  const int rc = deflate(&z, Z_FINISH);
  idat.resize(z.total_out);
  deflateEnd(&z);
  if (rc != Z_STREAM_END) throw std::runtime_error("zlib deflate failed");

  std::vector<std::uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  out.reserve(idat.size() + 64);
  std::vector<std::uint8_t> ihdr;
  put_u32(ihdr, static_cast<std::uint32_t>(w));
  put_u32(ihdr, static_cast<std::uint32_t>(h));
  ihdr.insert(ihdr.end(), {8, 0, 0, 0, 0});  // 8-bit greyscale, deflate, adaptive filtering, no interlace
  put_chunk(out, "IHDR", ihdr.data(), ihdr.size());
  put_chunk(out, "IDAT", idat.data(), idat.size());
  put_chunk(out, "IEND", nullptr, 0);
  return out;
}

void save_gray_png(const std::filesystem::path& path, const GrayImage& image, int compression) {
  const std::vector<std::uint8_t> bytes = encode_gray_png(image, compression);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw IoError(path, "cannot open for writing");
  const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  if (std::fclose(f) != 0 || !ok) throw IoError(path, "write failed (disk full?)");
}

StereoImageStream::StereoImageStream(const EurocDataset& dataset) : dataset_(dataset) {}

void StereoImageStream::seek(std::size_t i) {
  SULVIO_ASSERT(i <= size(), "seek past the end of the stream");
  next_ = i;
}

GrayImage StereoImageStream::load(const ImageRecord& rec, const CameraCalibration& cam) const {
  const std::filesystem::path csv = rec.path.parent_path().parent_path() / "data.csv";
  GrayImage g;
  try {
    g = load_gray_image(rec.path);
  } catch (const IoError& e) {
    throw IoError(csv, rec.csv_line, rec.path.filename().string() + ": " + e.message());
  }
  if (g.width != cam.model->width() || g.height != cam.model->height()) {
    throw IoError(csv, rec.csv_line,
                  rec.path.filename().string() + " is " + std::to_string(g.width) + "x" + std::to_string(g.height) + ", " +
                      cam.name + "/sensor.yaml says " + std::to_string(cam.model->width()) + "x" +
                      std::to_string(cam.model->height()));
  }
  return g;
}

bool StereoImageStream::next(StereoImages* out) {
  if (next_ >= size()) return false;
  const StereoFrame& f = dataset_.stereo_frames()[next_];
  out->index = next_++;  // advance first: a bad frame is skipped by the next call
  out->t_ns = f.t_ns;
  out->cam0 = load(f.cam0, dataset_.cam0());
  out->cam1 = load(f.cam1, dataset_.cam1());
  return true;
}

}  // namespace sulvio
