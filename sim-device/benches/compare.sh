#!/usr/bin/env bash
# The simulated iCub's step rate beside MuJoCo's on the same model, back to back:
#   bash sim-device/benches/compare.sh
# MuJoCo needs `pip install mujoco icub-models`; without it only our bench runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo bench -q -p sim-device --bench device_step
if python3 -c "import mujoco, icub_models" 2>/dev/null; then
  python3 sim-device/benches/mujoco_step.py
else
  echo "(MuJoCo or icub-models not installed: pip install mujoco icub-models)"
fi
