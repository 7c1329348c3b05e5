// dpod: entry point. Finds the registered subcommand and runs it; every error ends as one clear line.
#include <cstdio>
#include <exception>
#include <iostream>

#include "cli.h"

namespace dpod::cli {

}  // namespace dpod::cli

static void print_help() {
  std::cout << "dpod: DPOD 6D object pose detection and refinement on any Vulkan device\n\n"
               "usage: dpod COMMAND [options]   (dpod help COMMAND for its options)\n\ncommands:\n";
  for (const auto& [name, c] : dpod::cli::registry()) {
    // The list shows a summary's first clause; `dpod help COMMAND` shows all of it.
    std::string first = c.summary.substr(0, c.summary.find("; "));
    std::printf("  %-16s %s\n", name.c_str(), first.c_str());
  }
  std::cout << "\ncommon options: --device INDEX|NAME (or DPOD_DEVICE) picks the Vulkan device\n";
}

int main(int argc, char** argv) {
  using namespace dpod::cli;
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "help" || args[0] == "--help" || args[0] == "-h") {
    if (args.size() >= 2) {
      std::string name = args[1] + (args.size() >= 3 ? " " + args[2] : "");
      auto it = registry().find(name);
      if (it == registry().end()) it = registry().find(args[1]);
      if (it != registry().end()) {
        std::cout << "dpod " << it->first << " " << it->second.usage << "\n  " << it->second.summary << "\n";
        return 0;
      }
    }
    print_help();
    return args.empty() ? 1 : 0;
  }
  // Longest match first: "bench ops" before "bench".
  const Command* cmd = nullptr;
  size_t consumed = 0;
  if (args.size() >= 2) {
    auto it = registry().find(args[0] + " " + args[1]);
    if (it != registry().end()) cmd = &it->second, consumed = 2;
  }
  if (!cmd) {
    auto it = registry().find(args[0]);
    if (it != registry().end()) cmd = &it->second, consumed = 1;
  }
  if (!cmd) {
    std::cerr << "dpod: unknown command '" << args[0] << "' (dpod help lists them)\n";
    return 2;
  }
  std::vector<std::string> rest(args.begin() + consumed, args.end());
  bool wants_help = false;
  for (const auto& a : rest) wants_help = wants_help || a == "--help" || a == "-h";
  if (wants_help) {
    std::cout << "dpod " << cmd->name << " " << cmd->usage << "\n  " << cmd->summary << "\n";
    return 0;
  }
  try {
    return cmd->fn(Args(rest));
  } catch (const UsageError& e) {
    std::cerr << "dpod " << cmd->name << ": " << e.what() << "\nusage: dpod " << cmd->name << " " << cmd->usage
              << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "dpod " << cmd->name << ": error: " << e.what() << "\n";
    return 1;
  }
}
