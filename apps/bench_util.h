// Timing helpers for the `dpod bench` commands: medians over repeats after a warm-up, and a plain table.
#pragma once
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <functional>
#include <string>
#include <vector>

namespace dpod::bench {

// Process CPU time in ms (all threads): with DPOD_BENCH_CLOCK=cpu, benchmarks report it instead of wall
// time, which makes A/B comparisons of kernels robust on a shared, loaded machine.
inline double process_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

// Median time in ms of `fn` over `repeats` runs, after `warmup` untimed runs (wall clock by default).
inline double median_ms(const std::function<void()>& fn, int repeats, int warmup = 1) {
  static const bool cpu_clock = [] {
    const char* e = std::getenv("DPOD_BENCH_CLOCK");
    return e && std::string(e) == "cpu";
  }();
  for (int i = 0; i < warmup; ++i) fn();
  std::vector<double> t;
  for (int i = 0; i < std::max(repeats, 1); ++i) {
    if (cpu_clock) {
      double a = process_cpu_ms();
      fn();
      t.push_back(process_cpu_ms() - a);
      continue;
    }
    auto a = std::chrono::steady_clock::now();
    fn();
    auto b = std::chrono::steady_clock::now();
    t.push_back(std::chrono::duration<double, std::milli>(b - a).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

struct Table {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  void print() const {
    std::vector<size_t> w(header.size(), 0);
    for (size_t i = 0; i < header.size(); ++i) w[i] = header[i].size();
    for (const auto& r : rows)
      for (size_t i = 0; i < r.size() && i < w.size(); ++i) w[i] = std::max(w[i], r[i].size());
    auto line = [&](const std::vector<std::string>& r) {
      std::string s = "|";
      for (size_t i = 0; i < w.size(); ++i) {
        std::string c = i < r.size() ? r[i] : "";
        s += " " + c + std::string(w[i] - c.size(), ' ') + " |";
      }
      std::printf("%s\n", s.c_str());
    };
    line(header);
    std::string sep = "|";
    for (size_t i = 0; i < w.size(); ++i) sep += std::string(w[i] + 2, '-') + "|";
    std::printf("%s\n", sep.c_str());
    for (const auto& r : rows) line(r);
  }
};

inline std::string fmt(double v, int decimals = 2) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

}  // namespace dpod::bench
