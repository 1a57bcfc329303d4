// What does a run's arithmetic: LibTorch's version and thread count, and the BLAS kernels
// behind its matrix multiplies. The numbers of a run depend on them: on smacsim 3m the
// metrics move with OpenBLAS's kernel set (OPENBLAS_CORETYPE=Haswell against the kernels
// OpenBLAS picks itself on an AVX-512 machine; docs/results.md), so a run's log records
// them beside its seed.
#pragma once

#include <string>

namespace utopia::runner {

struct BlasInfo {
  std::string library;   // "OpenBLAS 0.3.21 ...", or "" when OpenBLAS is not loaded
  std::string core;      // the kernel set OpenBLAS chose (its corename), or ""
  std::string coretype;  // OPENBLAS_CORETYPE as set in the environment, or "" when unset
};

// Asks the loaded OpenBLAS, if there is one (found at run time: no link dependency).
BlasInfo blas_info();

// One line for a run's log, e.g. "LibTorch 1.13.0, 1 thread; OpenBLAS 0.3.21 ... core
// Cooperlake (OPENBLAS_CORETYPE unset)".
std::string describe_compute();

}  // namespace utopia::runner
