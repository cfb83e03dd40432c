#include "sulvio/frontend/image_stream.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sulvio/core/assert.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {

GrayImage load_gray_image(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw IoError(path, "image not found");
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
