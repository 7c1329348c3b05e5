#!/usr/bin/env bash
# The dependency rule of docs/ARCHITECTURE.md: a module includes only itself and the modules below it.
#   runtime, pose  <-  renderer  <-  pipeline  <-  apps, api (the public C++ API)  <-  python
# python/ sees the public header (dpod/) only, as a user's program does.
# Prints every include that points up (or sideways between runtime and pose) and fails if there is one.
# Usage: check_layers.sh SOURCE_DIR
set -euo pipefail
cd "$1"
declare -A allowed=(
  [runtime]="runtime"
  [pose]="pose"
  [renderer]="renderer runtime pose"
  [pipeline]="pipeline renderer pose runtime"
  [apps]="apps pipeline renderer pose runtime"
  [api]="dpod pipeline renderer pose runtime"
  [python]="dpod"
)
bad=0 checked=0
for module in runtime pose renderer pipeline apps api python; do
  while IFS=: read -r file line target; do
    checked=$((checked + 1))
    case " ${allowed[$module]} " in
      *" $target "*) ;;
      *) echo "$file:$line: $module includes $target/ (allowed: ${allowed[$module]})"; bad=$((bad + 1)) ;;
    esac
  done < <(grep -rnoE --include='*.h' --include='*.cpp' --include='*.inc' '^#include "[a-z_]+/' "$module" |
           sed -E 's/#include "([a-z_]+)\//\1/')
done
[ $checked -gt 100 ] || { echo "FAIL: only $checked module includes found: is $1 the source tree?"; exit 1; }
[ $bad -eq 0 ] || { echo "FAIL: $bad upward includes"; exit 1; }
echo "ok: $checked includes between modules, none pointing up"
