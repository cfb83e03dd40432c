// Internal: an OpenCV image written to a file, failures as IoError naming it.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "sulvio/core/io_error.hpp"

namespace sulvio::detail {

inline void write_image(const std::filesystem::path& file, const cv::Mat& image) {
  bool ok = false;
  try {
    ok = cv::imwrite(file.string(), image);
  } catch (const cv::Exception& e) {
    throw IoError(file, std::string("cannot write the image: ") + e.what());
  }
  if (!ok) throw IoError(file, "cannot write the image");
}

}  // namespace sulvio::detail
