#include "png_decoder.hpp"

#include <libdeflate.h>

#include <cstdlib>
#include <cstring>
#include <memory>

namespace sulvio::detail {
namespace {

std::uint32_t be32(const std::uint8_t* p) {
  return (std::uint32_t(p[0]) << 24) | (std::uint32_t(p[1]) << 16) | (std::uint32_t(p[2]) << 8) | std::uint32_t(p[3]);
}

struct DecompressorDeleter {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

/// One decompressor per thread (allocation is not free, and a decompressor is not thread-safe).
libdeflate_decompressor* decompressor() {
  thread_local std::unique_ptr<libdeflate_decompressor, DecompressorDeleter> d(libdeflate_alloc_decompressor());
  return d.get();
}

int paeth(int a, int b, int c) {
  const int p = a + b - c;
  const int pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  if (pa <= pb && pa <= pc) return a;
  return pb <= pc ? b : c;
}

}  // namespace

PngDecode decode_gray8_png(const std::vector<std::uint8_t>& bytes, GrayImage* out, std::string* why) {
  static const std::uint8_t kSig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  auto corrupt = [&](const std::string& m) {
    *why = m;
    return PngDecode::kCorrupt;
  };
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kSig, 8) != 0) return corrupt("not a PNG file (bad signature)");
  std::size_t pos = 8;
  std::uint32_t w = 0, h = 0;
  bool have_ihdr = false, have_iend = false;
  // Scratch buffers kept per thread: fresh 360 kB allocations per image would each be page-faulted
  // in anew (mmap'ed by malloc), which costs more than the decoding here.
  thread_local std::vector<std::uint8_t> idat, raw;
  idat.clear();
  const std::uint8_t* single = nullptr;  // the data of the only IDAT chunk (no copy needed)
  std::size_t single_len = 0, idat_chunks = 0;
  while (pos + 12 <= bytes.size()) {
    const std::uint32_t len = be32(&bytes[pos]);
    if (len > bytes.size() - pos - 12) return corrupt("truncated (a chunk runs past the end of the file)");
    const std::uint8_t* type = &bytes[pos + 4];
    const std::uint8_t* data = type + 4;
    const std::uint32_t crc = be32(data + len);
    if (libdeflate_crc32(0, type, len + 4) != crc) return corrupt("CRC mismatch in chunk " + std::string(reinterpret_cast<const char*>(type), 4));
    if (std::memcmp(type, "IHDR", 4) == 0) {
      if (len != 13) return corrupt("IHDR has the wrong length");
      w = be32(data), h = be32(data + 4);
      // 8-bit greyscale, deflate, standard filtering, no interlace; anything else goes to OpenCV.
      if (data[8] != 8 || data[9] != 0 || data[10] != 0 || data[11] != 0 || data[12] != 0) return PngDecode::kUnsupported;
      // A damaged header must not make us allocate gigabytes: 2^26 pixels is 9x a 4K frame.
      if (w == 0 || h == 0 || static_cast<std::uint64_t>(w) * h > (1ull << 26)) return corrupt("invalid image size");
      have_ihdr = true;
    } else if (std::memcmp(type, "IDAT", 4) == 0) {
      if (idat_chunks++ == 0) {
        single = data, single_len = len;
      } else {
        if (idat_chunks == 2) idat.assign(single, single + single_len);
        idat.insert(idat.end(), data, data + len);
      }
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      have_iend = true;
      break;
    } else if (!(type[0] & 0x20)) {
      return PngDecode::kUnsupported;  // a critical chunk this decoder does not know
    }
    pos += 12 + len;
  }
  if (!have_ihdr) return corrupt("no IHDR chunk");
  if (!have_iend) return corrupt("truncated (no IEND chunk)");
  const std::size_t stride = static_cast<std::size_t>(w) + 1;
  raw.resize(stride * h);
  const std::uint8_t* in = idat_chunks > 1 ? idat.data() : single;
  const std::size_t in_len = idat_chunks > 1 ? idat.size() : single_len;
  std::size_t got = 0;
  if (idat_chunks == 0 || libdeflate_zlib_decompress(decompressor(), in, in_len, raw.data(), raw.size(), &got) != LIBDEFLATE_SUCCESS ||
      got != raw.size())
    return corrupt("the compressed image data is damaged or too short");
  out->width = static_cast<int>(w);
  out->height = static_cast<int>(h);
  out->pixels.resize(static_cast<std::size_t>(w) * h);
  std::uint8_t* px = out->pixels.data();
  for (std::size_t y = 0; y < h; ++y) {
    const std::uint8_t filter = raw[y * stride];
    const std::uint8_t* src = &raw[y * stride + 1];
    std::uint8_t* row = px + y * w;
    const std::uint8_t* up = y ? row - w : nullptr;
    switch (filter) {
      case 0: std::memcpy(row, src, w); break;
      case 1:
        row[0] = src[0];
        for (std::size_t x = 1; x < w; ++x) row[x] = static_cast<std::uint8_t>(src[x] + row[x - 1]);
        break;
      case 2:
        if (!up) std::memcpy(row, src, w);
        else
          for (std::size_t x = 0; x < w; ++x) row[x] = static_cast<std::uint8_t>(src[x] + up[x]);
        break;
      case 3:
        for (std::size_t x = 0; x < w; ++x) {
          const int a = x ? row[x - 1] : 0, b = up ? up[x] : 0;
          row[x] = static_cast<std::uint8_t>(src[x] + ((a + b) >> 1));
        }
        break;
      case 4:
        for (std::size_t x = 0; x < w; ++x) {
          const int a = x ? row[x - 1] : 0, b = up ? up[x] : 0, c = (x && up) ? up[x - 1] : 0;
          row[x] = static_cast<std::uint8_t>(src[x] + paeth(a, b, c));
        }
        break;
      default: return corrupt("unknown row filter " + std::to_string(filter) + " in row " + std::to_string(y));
    }
  }
  return PngDecode::kOk;
}

}  // namespace sulvio::detail
