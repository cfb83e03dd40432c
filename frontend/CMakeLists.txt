# frontend: image work only. OpenCV is private: public headers use sulvio::GrayImage.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs imgproc video calib3d)
find_package(ZLIB REQUIRED)
find_path(LIBDEFLATE_INCLUDE_DIR libdeflate.h REQUIRED)
find_library(LIBDEFLATE_LIBRARY deflate REQUIRED)

add_library(sulvio_frontend
  src/debug_draw.cpp
  src/image_stream.cpp
  src/stereo_frontend.cpp
  src/patch_refiner.cpp
  src/png_decoder.cpp
)
add_library(sulvio::frontend ALIAS sulvio_frontend)
target_include_directories(sulvio_frontend PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(sulvio_frontend SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS} ${LIBDEFLATE_INCLUDE_DIR})
target_link_libraries(sulvio_frontend PUBLIC sulvio::core PRIVATE ${OpenCV_LIBS} ZLIB::ZLIB ${LIBDEFLATE_LIBRARY} sulvio_warnings)
