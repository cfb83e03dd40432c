// Lazy image loading for an EuRoC dataset: stereo frames are decoded one at a time, in time order,
// when the caller asks for them (the dataset itself only lists and checks the files).
#pragma once

#include <filesystem>

#include "sulvio/core/euroc.hpp"
#include "sulvio/core/image.hpp"

namespace sulvio {

/// Decode an 8-bit image as grayscale (colour images are converted). Throws IoError naming the file
/// for a missing, unreadable, corrupt or 16-bit image.
GrayImage load_gray_image(const std::filesystem::path& path);

/// Encode an 8-bit grayscale image as PNG (zlib level `compression`, 0-9) and write it. Throws
/// IoError naming the file if it cannot be written.
void save_gray_png(const std::filesystem::path& path, const GrayImage& image, int compression = 1);
/// The PNG bytes of an image, without touching the disk.
std::vector<std::uint8_t> encode_gray_png(const GrayImage& image, int compression = 1);

struct StereoImages {
  std::size_t index = 0;  ///< position in dataset.stereo_frames()
  int64_t t_ns = 0;
  GrayImage cam0, cam1;
};

class StereoImageStream {
 public:
  /// The dataset must outlive the stream.
  explicit StereoImageStream(const EurocDataset& dataset);

  /// Decode the next stereo pair; false at the end. A missing or corrupt image, or one whose size
  /// differs from sensor.yaml, throws IoError naming the image and its data.csv line; the stream has
  /// then moved past that frame, so a caller that catches the error can go on with the next one.
  bool next(StereoImages* out);

  std::size_t position() const { return next_; }
  std::size_t size() const { return dataset_.stereo_frames().size(); }
  /// Jump to frame i (0 <= i <= size()).
  void seek(std::size_t i);

 private:
  GrayImage load(const ImageRecord& rec, const CameraCalibration& cam) const;
  const EurocDataset& dataset_;
  std::size_t next_ = 0;
};

}  // namespace sulvio
