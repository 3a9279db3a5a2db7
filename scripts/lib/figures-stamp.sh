# Sourced by the scripts that write figures into the repository: with
# `write=true` the working tree must be committed (the figures name the
# commit they measured). Sets $commit, $date and $machine. Needs $name
# (the script's name, for the message).
if ${write:-false} && [[ -n $(git status --porcelain --untracked-files=no) ]]; then
  echo "$name: commit your changes first: the figures name the commit they measured" >&2
  exit 1
fi
commit=$(git rev-parse --short HEAD)
date=$(date -u '+%Y-%m-%d %H:%M UTC')
machine="$(lscpu | sed -n 's/^Model name: *//p' | head -n 1), $(nproc) cores, $(free -g | awk '/^Mem:/ {print $2}') GiB, $(uname -sr)"
