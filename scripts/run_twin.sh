#!/usr/bin/env bash
# Set everything up on a fresh machine (see setup_env.sh) and run the digital twin.
#
#   ./scripts/run_twin.sh                    # the paper's case for 10 s of simulated time
#   ./scripts/run_twin.sh --duration 60      # any arguments go to rotor-impact-twin instead
#
# The bag goes to runs/ in the checkout (ignored by git), unless --bag or --no-record is given.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# shellcheck source=scripts/setup_env.sh
source "$here/setup_env.sh"

if [ "$#" -eq 0 ]; then
    set -- --duration 10
fi
chosen=no
for argument in "$@"; do
    case "$argument" in
        --bag|--bag=*|--no-record) chosen=yes ;;
    esac
done
if [ "$chosen" = no ]; then
    runs="$(dirname "$here")/runs"
    mkdir -p "$runs"
    set -- "$@" --bag "$runs/rotor_impact_sim_$(date +%Y_%m_%d-%H_%M_%S)_$$"
fi
exec rotor-impact-twin "$@"
