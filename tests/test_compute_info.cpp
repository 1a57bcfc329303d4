#include <cstdlib>
#include <string>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/runner/compute_info.h"

using utopia::runner::blas_info;
using utopia::runner::describe_compute;

TEST_CASE("describe_compute names LibTorch's threads and the OpenBLAS kernel set in use") {
  const int before = torch::get_num_threads();
  torch::set_num_threads(1);
  const std::string line = describe_compute();
  torch::set_num_threads(before);
  CHECK(line.rfind("LibTorch 1.13.0, 1 thread; ", 0) == 0);

  // The install step brings OpenBLAS (rule 7); it answers at run time through dlsym.
  const utopia::runner::BlasInfo b = blas_info();
  REQUIRE(b.library.rfind("OpenBLAS ", 0) == 0);
  REQUIRE_FALSE(b.core.empty());
  const char* env = std::getenv("OPENBLAS_CORETYPE");
  CHECK(b.coretype == (env ? env : ""));
  const std::string tail =
      ", core " + b.core + " (OPENBLAS_CORETYPE " + (env ? std::string(env) : "unset") + ")";
  REQUIRE(line.size() > tail.size());
  CHECK(line.substr(line.size() - tail.size()) == tail);
  CHECK(line.find(b.library) != std::string::npos);
  // A core type set in the environment is the one OpenBLAS uses.
  if (env && std::string(env) == "Haswell") CHECK(b.core == "Haswell");
}
