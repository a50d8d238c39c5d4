#!/usr/bin/env bash
# The wrench QP against OSQP in the same run: the criterion benchmark of the persistent
# clarabel solver (controllers/benches/wrench_qp.rs), then the same problem and sequence of
# demands in OSQP through Python (wrench_qp_osqp.py; pip install osqp scipy).
#   bash controllers/benches/wrench_qp_compare.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo bench -q -p controllers --bench wrench_qp -- --warm-up-time 1 --measurement-time 3 wrench_qp_persistent_solve 2>&1 \
  | grep -E "^wrench_qp|time:"
python3 controllers/benches/wrench_qp_osqp.py
