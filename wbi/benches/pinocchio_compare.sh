#!/usr/bin/env bash
# wbi against Pinocchio's C++ on this machine, like for like: the same 23-DoF floating-base
# iCub and state, both built for generic x86-64, the median of ROUNDS interleaved rounds
# (default 5) of `model_bench --json` and the C++ program of pinocchio_cpp/. Pinocchio comes
# from the PyPI `pin` wheel (its headers; Eigen from libeigen3-dev); the C++ build takes about
# 3 minutes and 4.5 GB and is cached under target/pinocchio-bench.
#   bash wbi/benches/pinocchio_compare.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-5}
out=target/pinocchio-bench
mkdir -p "$out"
prefix=$(python3 -c 'import pinocchio, os; print(os.path.abspath(os.path.join(os.path.dirname(pinocchio.__file__), "../../../..")))')
[ -d "$prefix/include/pinocchio" ] || { echo "no Pinocchio headers under $prefix (pip install pin)" >&2; exit 1; }
[ -d /usr/include/eigen3 ] || { echo "no Eigen headers (apt-get install libeigen3-dev)" >&2; exit 1; }
src=wbi/benches/pinocchio_cpp/main.cpp
stamp="$(sha256sum "$src" | cut -c1-16)-$(python3 -c 'import pinocchio; print(pinocchio.__version__)')"
if [ ! -x "$out/pin_bench-$stamp" ]; then
  echo "building Pinocchio's timing program (about 3 minutes)..." >&2
  # Pinocchio's CMake config asks for these Boost limits (its joint variant has 25 types).
  g++ -O3 -DNDEBUG -march=x86-64 -std=c++17 -w \
    -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS \
    -DBOOST_FUSION_INVOKE_MAX_ARITY=12 -I"$prefix/include" -I/usr/include/eigen3 "$src" \
    -o "$out/pin_bench-$stamp" -L"$prefix/lib" -Wl,-rpath,"$prefix/lib" -lboost_serialization
fi
python3 wbi/benches/pinocchio_model.py "$out/icub.txt"
# model_bench is built for the default target (generic x86-64 unless RUSTFLAGS says otherwise).
cargo build --release -q -p wbi --example model_bench
for r in $(seq "$rounds"); do
  "$out/pin_bench-$stamp" "$out/icub.txt" > "$out/pin-$r.json"
  target/release/examples/model_bench --json > "$out/wbi-$r.json"
  echo "round $r/$rounds done" >&2
done
python3 - "$out" "$rounds" <<'PY'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
pin = [json.load(open(f"{out}/pin-{r}.json")) for r in range(1, rounds + 1)]
wbi = [json.load(open(f"{out}/wbi-{r}.json")) for r in range(1, rounds + 1)]
med = lambda rs, k: statistics.median(x[k] for x in rs)
# Pinocchio's faster convention where it has two (WORLD or LOCAL).
rows = [("RNEA", "rnea", ["rnea"]), ("CRBA", "crba", ["crba", "crba_local"]), ("FK, all frames", "fk_all", ["fk_all"]),
        ("frame Jacobian with its chain's FK", "jacobian_with_fk", ["jacobian_with_fk"]),
        ("CoM + CoM Jacobian", "com_jacobian", ["com_jacobian"]), ("centroidal momentum matrix", "cmm", ["cmm"]),
        ("ABA", "aba", ["aba", "aba_local"])]
print(f"median of {rounds} interleaved rounds, µs per call (nv = {pin[0]['nv']}, Pinocchio {pin[0]['frames']} frames)")
print("| algorithm | Pinocchio (C++) | wbi | wbi / Pinocchio |")
print("|---|---|---|---|")
for name, ours, theirs in rows:
    p = min(med(pin, k) for k in theirs)
    w = med(wbi, ours)
    print(f"| {name} | {p:.2f} | {w:.2f} | {w / p:.2f} |")
PY
