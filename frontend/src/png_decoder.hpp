// A fast decoder for the PNGs a stereo VIO reads by the thousand: 8-bit greyscale, not interlaced
// (EuRoC's and the simulator's). IDAT is inflated by libdeflate, rows are unfiltered here (PNG
// specification, 2nd ed., sec. 9: filter types None, Sub, Up, Average, Paeth), and every chunk's
// CRC-32 is checked. Other PNG kinds are not handled here: the caller falls back to OpenCV.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sulvio/core/image.hpp"

namespace sulvio::detail {

enum class PngDecode { kOk, kUnsupported, kCorrupt };

/// Decode PNG bytes. kUnsupported: a valid PNG of another kind (colour, 16-bit, interlaced, ...);
/// kCorrupt: broken (bad signature, truncated, CRC or inflate failure), with the reason in why.
PngDecode decode_gray8_png(const std::vector<std::uint8_t>& bytes, GrayImage* out, std::string* why);

}  // namespace sulvio::detail
