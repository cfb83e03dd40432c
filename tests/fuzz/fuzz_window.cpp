// Recorded windows (`sulvio run --record-windows`): the parser, and then what it accepted evaluated
// and solved for two LM iterations, so that no file the parser lets through can break a factor's or
// the solver's contract.
#include "fuzz_common.hpp"
#include "sulvio/estimator/window_record.hpp"
#include "sulvio/solver/solver.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  fuzz::expect_clean([&] {
    estimator::RecordedWindow w = estimator::read_window_record(fuzz::write_input("window.txt", data, size));
    solver::SolverOptions o;
    o.max_iterations = 2;
    solver::Solver(w.problem, w.values, o).solve();
  });
  return 0;
}
