#!/usr/bin/env bash
# Run the whole test suite on a fresh machine: sets up .venv (see setup_env.sh), then pytest.
#
#   ./scripts/run_tests.sh                 # everything under test/
#   ./scripts/run_tests.sh -k packaging    # extra arguments go to pytest as they are
#
# Exit code: pytest's (5 = no tests collected; .ci/run counts that as a failure).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# shellcheck source=scripts/setup_env.sh
source "$here/setup_env.sh"
cd "$ROTOR_ROOT"

# DDS isolation for the tests' ROS 2 nodes: loopback only, and a domain of this run's own so that
# parallel or leftover runs cannot cross-talk (ROTOR_TEST_DOMAIN_ID pins it, e.g. to debug).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROTOR_TEST_DOMAIN_ID:-$(( (RANDOM + $$) % 100 + 1 ))}"
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS
echo "run_tests: venv $ROTOR_VENV, ROS_DOMAIN_ID=$ROS_DOMAIN_ID," \
     "ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" >&2

exec python -m pytest -q "$@"
