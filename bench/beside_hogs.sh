#!/usr/bin/env bash
# Run a command beside two CPU hogs (issue 27: "make test green with two CPU hogs beside it"),
# and say its exit code and wall time; the hogs are this script's children and end with it.
#   bench/beside_hogs.sh make test
set -u
python3 -c "while True: pass" & h1=$!
python3 -c "while True: pass" & h2=$!
trap 'kill "$h1" "$h2" 2>/dev/null' EXIT
start=$(date +%s)
"$@"
rc=$?
echo "beside two CPU hogs: '$*' exited $rc after $(( $(date +%s) - start )) s"
exit "$rc"
