// dpod devices: lists the Vulkan devices with their type, API version and the limits dpod relies on, and
// which kernel family each gets (the subgroup kernels need one fixed subgroup size).
#include <cstdio>

#include "cli.h"
#include "runtime/device.h"
#include "runtime/vulkan_api.h"

DPOD_COMMAND("devices", "", "List the Vulkan devices (pick one with --device INDEX|NAME or DPOD_DEVICE)",
             [](const dpod::cli::Args& a) {
               a.allow_only({});
               auto devs = dpod::vk::list_devices();
               if (devs.empty()) {
                 std::fprintf(stderr, "no Vulkan device found: install mesa-vulkan-drivers (lavapipe)\n");
                 return 1;
               }
               std::printf("%-3s %-36s %-15s %-8s %-9s %-8s %-9s %-9s %-5s %-9s %s\n", "#", "name", "type",
                           "api", "wg-inv", "shared", "ssbo-max", "dev-mem", "sgrp", "kernels", "usable");
               for (const auto& d : devs) {
                 std::printf("%-3u %-36s %-15s %-8s %-9u %-8s %-9s %-9s %-5u %-9s %s\n", d.index,
                             d.name.c_str(), d.type.c_str(), d.api_string().c_str(),
                             d.max_workgroup_invocations,
                             (std::to_string(d.max_shared_memory / 1024) + "K").c_str(),
                             (std::to_string(d.max_storage_buffer_range >> 20) + "M").c_str(),
                             (std::to_string(d.device_local_bytes >> 20) + "M").c_str(), d.subgroup_size,
                             d.fixed_subgroup_kernels() ? "subgroup" : "plain",
                             d.usable ? "yes" : "no (needs Vulkan 1.1 + compute)");
               }
               for (const auto& d : devs)
                 if (d.name.find("llvmpipe") != std::string::npos) {
                   std::printf("\nlavapipe vector width: %s\n", dpod::vk::lavapipe_width_note().c_str());
                   break;
                 }
               return 0;
             });
