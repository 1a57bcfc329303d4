# Every dependency comes from a Debian 12 package; a missing one stops configuration
# with the name of the package to install (see third_party/README.md).
macro(utopia_require name debian_package)
  find_package(${name} ${ARGN} QUIET)
  if(NOT ${name}_FOUND)
    message(FATAL_ERROR
      "utopia needs ${name}, which was not found. Install it with: apt-get install ${debian_package}")
  endif()
endmacro()

utopia_require(Torch libtorch-dev 1.13)
utopia_require(Eigen3 libeigen3-dev)
utopia_require(CLI11 libcli11-dev)
utopia_require(nlohmann_json nlohmann-json3-dev)
utopia_require(fmt libfmt-dev)
utopia_require(ZLIB zlib1g-dev)
# Gloo, under LibTorch's c10d ProcessGroupGloo: the library comes with libtorch, its
# headers (which c10d's include) with libgloo-dev.
find_library(UTOPIA_GLOO gloo)
find_path(UTOPIA_GLOO_INCLUDE gloo/algorithm.h)
if(NOT UTOPIA_GLOO OR NOT UTOPIA_GLOO_INCLUDE)
  message(FATAL_ERROR "utopia needs Gloo's headers and library, which were not found. Install them with: apt-get install libgloo-dev")
endif()
if(UTOPIA_BUILD_TESTS)
  utopia_require(Catch2 catch2 2)
endif()

# LibTorch silently falls back to the reference BLAS, about 17x slower: warn when OpenBLAS is absent.
find_file(UTOPIA_OPENBLAS libopenblas.so.0 PATHS /usr/lib/x86_64-linux-gnu/openblas-openmp
          /usr/lib/x86_64-linux-gnu/openblas-pthread /usr/lib/aarch64-linux-gnu/openblas-openmp NO_DEFAULT_PATH)
if(NOT UTOPIA_OPENBLAS)
  message(WARNING "OpenBLAS not found: LibTorch will use the reference BLAS (about 17x slower). "
                  "Install it with: apt-get install libopenblas0-openmp")
endif()
