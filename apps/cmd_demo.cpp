// dpod demo: the main job (a bundled model detecting bundled, procedurally built objects in rendered scenes)
// is not built yet: it needs a model trained on those objects (issue 6). Until then the command says so
// and points at what runs today, instead of an "unknown command".
#include <cstdio>

#include "cli.h"

DPOD_COMMAND("demo", "[--scenes N] [--seed S]", "Detect bundled objects in rendered scenes (not available yet)",
             [](const dpod::cli::Args&) {
               std::fprintf(stderr,
                            "dpod demo: not available yet: it needs a bundled model trained on bundled objects "
                            "(issue 6).\nWhat runs today, with LM-O beside the repository:\n"
                            "  ./build/dpod eval --dataset ../shared/datasets/lmo --oracle\n"
                            "  ./build/dpod bench ops\n");
               return 1;
             });
