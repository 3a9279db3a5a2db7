#!/usr/bin/env bash
# cargo-deny as scripts/setup.sh installed it (pip puts it in Python's
# scripts folder, or the user's when site-packages is not writable, which
# need not be on PATH): runs it with the arguments given.
set -euo pipefail
if command -v cargo-deny >/dev/null; then
  exec cargo-deny "$@"
fi
for dir in "$(python3 -c 'import sysconfig; print(sysconfig.get_path("scripts"))')" \
           "$(python3 -c 'import os, sysconfig; print(sysconfig.get_path("scripts", f"{os.name}_user"))')"; do
  [[ -x $dir/cargo-deny ]] && exec "$dir/cargo-deny" "$@"
done
echo "cargo-deny is missing: run scripts/setup.sh" >&2
exit 127
