# Use ccache when it is installed (Debian package: ccache).
find_program(UTOPIA_CCACHE ccache)
if(UTOPIA_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${UTOPIA_CCACHE}")
  # Precompiled headers need these to be cacheable.
  set(ENV{CCACHE_SLOPPINESS} "pch_defines,time_macros,include_file_mtime,include_file_ctime")
endif()
