#!/usr/bin/env python3
"""Regenerates entries of scenario_metrics.json from fresh runs (a regression baseline: our
own numbers, not the thesis's). Usage, from the workspace root after a deliberate change:

    python3 controllers/wbc/tests/regenerate_metrics.py NAME/VARIANT...

Each entry keeps the tolerances it had per number; a new number gets 2 % (absolute 1e-6),
and 0/1 flags (`*upright`) must match exactly. The runs are CI's: `--quick` (push-recovery
reduced to two feet, forward, 20 N steps). Say why in the commit."""

import json
import pathlib
import subprocess
import sys
import tempfile

STORED = pathlib.Path(__file__).with_name("scenario_metrics.json")


def main(runs):
    stored = json.loads(STORED.read_text())
    for run in runs:
        name, variant = run.split("/")
        with tempfile.TemporaryDirectory() as out:
            text = subprocess.run(
                ["cargo", "run", "-q", "--release", "-p", "wbc", "--", "scenario", name,
                 "--variant", variant, "--json", "--quick", "--out", out],
                check=True, capture_output=True, text=True).stdout
        report = json.loads(text.strip().splitlines()[-1])
        old = stored.get(run, {}).get("metrics", {})
        metrics = {}
        for key, value in report["numbers"].items():
            if not isinstance(value, (int, float)):
                continue
            exact = key.endswith("upright")
            tol = old.get(key, {"rel": 0.0 if exact else 0.02, "abs": 0.0 if exact else 1e-6})
            metrics[key] = {"value": value, "rel": tol["rel"], "abs": tol["abs"]}
        stored[run] = {"claims_holding": [c["holds"] for c in report["claims"]], "metrics": metrics}
        print(f"{run}: {len(metrics)} numbers, claims {stored[run]['claims_holding']}")
    STORED.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
