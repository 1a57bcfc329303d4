#include "utopia/runner/compute_info.h"

#include <dlfcn.h>

#include <cstdlib>

#include <fmt/format.h>
#include <torch/torch.h>

namespace utopia::runner {

namespace {
// OpenBLAS's own queries, looked up in the process: null when another BLAS is loaded.
std::string call_openblas(const char* name) {
  using Query = char* (*)();
  void* symbol = ::dlsym(RTLD_DEFAULT, name);
  if (!symbol) return "";
  const char* text = reinterpret_cast<Query>(symbol)();
  std::string out = text ? text : "";
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}
}  // namespace

BlasInfo blas_info() {
  BlasInfo b;
  b.library = call_openblas("openblas_get_config");
  b.core = call_openblas("openblas_get_corename");
  const char* env = std::getenv("OPENBLAS_CORETYPE");
  b.coretype = env ? env : "";
  return b;
}

std::string describe_compute() {
  const int threads = torch::get_num_threads();
  std::string out =
      fmt::format("LibTorch {}, {} thread{}", TORCH_VERSION, threads, threads == 1 ? "" : "s");
  const BlasInfo b = blas_info();
  if (b.library.empty()) return out + "; BLAS: not OpenBLAS";
  return fmt::format("{}; {}, core {} (OPENBLAS_CORETYPE {})", out, b.library,
                     b.core.empty() ? "?" : b.core, b.coretype.empty() ? "unset" : b.coretype);
}

}  // namespace utopia::runner
