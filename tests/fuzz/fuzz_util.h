// Shared by the fuzz targets (tests/fuzz/fuzz_*.cpp). Each target feeds one loader arbitrary bytes; a refusal
// (an exception) is the expected outcome for garbage and must be one printable line. Crashes, hangs,
// sanitizer reports and allocations past libFuzzer's limits are the bugs. Built two ways
// (tests/fuzz/CMakeLists.txt): with clang's libFuzzer (scripts/fuzz.sh), and with replay_main.cpp as a plain
// program that ctest runs over the committed corpus.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <string>

namespace dpod::fuzz {

// The input as a file for loaders that take a path: one per process (libFuzzer runs inputs one at a time).
inline std::string as_file(const uint8_t* data, size_t size, const char* suffix) {
  const std::string path = "/tmp/dpod_fuzz_" + std::to_string(getpid()) + suffix;
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

// Runs a loader; an exception must carry one line of printable text.
template <typename F>
int refuse_cleanly(F&& load) {
  try {
    load();
  } catch (const std::exception& e) {
    const char* m = e.what();
    if (!*m || std::strchr(m, '\n')) {
      std::fprintf(stderr, "refusal is not one line: [%s]\n", m);
      std::abort();
    }
  }
  return 0;
}

}  // namespace dpod::fuzz
