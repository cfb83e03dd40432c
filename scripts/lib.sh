# Shared by scripts/demo and scripts/test: install missing Debian packages, then configure and
# build incrementally into build/ (Release). Source it; do not run it.
set -euo pipefail

SULVIO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SULVIO_BUILD="${SULVIO_BUILD:-$SULVIO_ROOT/build}"

# Eigen 3.4, SuiteSparse (CHOLMOD), OpenCV 4.6, spdlog, CLI11, nlohmann-json, Catch2 v2, yaml-cpp,
# Ceres (benchmarks only), numpy for the independent evaluation reference in tests/reference,
# matplotlib for `sulvio report`'s plots, Pillow for tools/realism/gain_probe.py (its test), GNU parallel for the sweep
# test (`sulvio batch --emit-jobs`).
SULVIO_PACKAGES=(cmake g++ make pkg-config libeigen3-dev libsuitesparse-dev libopencv-dev zlib1g-dev libdeflate-dev libspdlog-dev
  libcli11-dev nlohmann-json3-dev catch2 libyaml-cpp-dev libceres-dev python3 python3-numpy python3-matplotlib python3-pil parallel)

sulvio_install_deps() {
  local missing=()
  for p in "${SULVIO_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]})); then
    echo "== installing Debian packages: ${missing[*]}"
    local sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

# SULVIO_SANITIZE=address (ASan + UBSan) or thread (TSan) builds into build-asan/ or build-tsan/
# instead, with debug info and frame pointers; a sanitizer report fails the test that triggers it.
SULVIO_CMAKE_ARGS=(-DCMAKE_BUILD_TYPE=Release)
case "${SULVIO_SANITIZE:-}" in
  "") ;;
  address)
    SULVIO_BUILD="$SULVIO_ROOT/build-asan"
    SULVIO_CMAKE_ARGS=(-DCMAKE_BUILD_TYPE=RelWithDebInfo
      "-DCMAKE_CXX_FLAGS=-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
      "-DCMAKE_EXE_LINKER_FLAGS=-fsanitize=address,undefined")
    export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}" UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}" ;;
  thread)
    SULVIO_BUILD="$SULVIO_ROOT/build-tsan"
    SULVIO_CMAKE_ARGS=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS=-fsanitize=thread -fno-omit-frame-pointer"
      "-DCMAKE_EXE_LINKER_FLAGS=-fsanitize=thread")
    export TSAN_OPTIONS="${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1}" ;;
  *) echo "SULVIO_SANITIZE must be address or thread, not '$SULVIO_SANITIZE'" >&2; exit 2 ;;
esac

sulvio_build() {
  local jobs
  jobs="$(nproc 2>/dev/null || echo 2)"
  if [ ! -f "$SULVIO_BUILD/CMakeCache.txt" ]; then
    cmake -S "$SULVIO_ROOT" -B "$SULVIO_BUILD" "${SULVIO_CMAKE_ARGS[@]}"
  fi
  cmake --build "$SULVIO_BUILD" -j "$jobs"
}
