#!/usr/bin/env bash
# The GPU tables in one run (docs/vpl.md, "The GPU run"): unpack the bundle that
# benchmarks/gpu/bundle.py built, check that the variant works, then the VPL table (1920x1152,
# 65,536 VPLs), the VPL stage split and the path-tracing equal-time table on it, each under its
# own time limit (540 s in all) so that a slow step still leaves the others' JSON. Results go to $OUT.
#
#   on a CUDA machine:  OUT=results bash benchmarks/gpu/run.sh   (with .gpu/site.zip in the tree)
#   dry run here (a bundle from bundle.py --python 3.11 --variant llvm_ad_rgb --out /tmp/local.zip):
#                 BUNDLE=/tmp/local.zip VARIANT=llvm_ad_rgb RES=240x144 VPLS=1024 PT_SECONDS=0.3 PT_RES=48x27 \
#                 PY=.venv/bin/python OUT=/tmp/gpu-dry bash benchmarks/gpu/run.sh  (52 s here)
set -uo pipefail
BUNDLE=${BUNDLE:-.gpu/site.zip}
VARIANT=${VARIANT:-cuda_ad_rgb}
RES=${RES:-1920x1152}
VPLS=${VPLS:-65536}
PT_SECONDS=${PT_SECONDS:-4}
PT_RES=${PT_RES:-160x90}
OUT=${OUT:?set OUT to the folder for the results}
PY=${PY:-python3}
mkdir -p "$OUT"
SITE=$(mktemp -d)
[ -f "$BUNDLE" ] || { echo "run.sh: no $BUNDLE: build it with benchmarks/gpu/bundle.py" >&2; exit 2; }
"$PY" -m zipfile -e "$BUNDLE" "$SITE" || exit 2
export PYTHONPATH="$SITE:$PWD/src" SLC_VARIANT=$VARIANT PYTHONUNBUFFERED=1 MPLBACKEND=Agg
LOG="$OUT/log.txt"  # one log beside the JSON files
# Dr.Jit opens libcuda and OptiX's libnvoptix itself; point it at the driver's copies where the
# loader's cache does not list them (the driver may be a mount outside the usual paths).
for lib in libcuda.so.1:DRJIT_LIBCUDA_PATH libnvoptix.so.1:DRJIT_LIBOPTIX_PATH; do
    name=${lib%%:*} var=${lib##*:}
    if ! ldconfig -p 2>/dev/null | grep -q "$name"; then
        found=$(find /usr/local/nvidia /usr/lib /usr/lib64 -name "$name" 2>/dev/null | head -1)
        [ -n "$found" ] && export "$var=$found"
    fi
done
{ date -u; nvidia-smi 2>&1 | head -15; "$PY" --version; env | grep -E "^DRJIT_|^LD_LIBRARY_PATH" ;
  ldconfig -p 2>/dev/null | grep -E "libcuda|libnvoptix"; } > "$LOG"

step() {  # step NAME SECONDS COMMAND...: run with a time limit, its output appended to the log
    local name=$1 limit=$2; shift 2
    local t0=$SECONDS
    echo "== $name" >> "$LOG"
    timeout "$limit" "$@" >> "$LOG" 2>&1
    local rc=$?
    echo "== $name: exit $rc after $((SECONDS - t0)) s" | tee -a "$LOG"
    return $rc
}

step smoke 90 "$PY" - <<PYEOF || exit 1
import time
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import pipeline
print("variant", mi.variant(), "drjit", dr.__version__, "mitsuba", mi.__version__, "from", mi.__file__)
scene = load("vpl-room", (64, 40))
r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024))
for k in range(4):  # at 64 x 40 a frame's time is its fixed cost (Python, launches, syncs): 21 ms on the 2-core CPU
    t = time.perf_counter(); f = r.frame(index=k)
    print("frame", k, "%.1f ms" % (1e3 * (time.perf_counter() - t)), {s: round(v, 2) for s, v in f.timings_ms.items()})
PYEOF
step vpl_table 220 "$PY" benchmarks/vpl_table.py --res "$RES" --vpls "$VPLS" --frames 5 --no-denoisers --sweep "" \
    --images "" --out "$OUT/vpl_table_gpu.json"
step vpl_stages 80 "$PY" benchmarks/vpl_stages.py --res "$RES" --vpls "$VPLS" --frames 5 --out "$OUT/vpl_stages_gpu.json"
step pt_equal_time 150 "$PY" benchmarks/slc_equal_time.py --scenes building-5k city dim-room --res "$PT_RES" \
    --seconds "$PT_SECONDS" --passes 16 --reference-spp 1024 --refs "$SITE/refs" --out "$OUT/slc_equal_time_gpu.json"
grep "^== .*exit" "$LOG"
