#!/usr/bin/env bash
# The GPU check: one command on a bare GPU machine with no network, under 5 minutes on one H100.
#
#   tools/gpu_check.sh [--out DIR]     installs the carried wheels (.whl/, from `make gpu-wheels`) into a scratch
#                                      target, unpacks the EGL/GL loaders, then runs tools/gpu_check.py
#   tools/gpu_check.sh --smoke [--out DIR]   the same stages on the CPU with the tiny model (no install)
#
# Writes DIR/gpu_check.json (rewritten as each stage finishes) and DIR/gpu_check.log; DIR defaults to
# $OUT/gpu-check where $OUT is set (the device tool's returned folder), else runs/gpu-check.
# PYTHON picks the interpreter (default python3); GPU_CHECK_TIMEOUT the Python part's limit in seconds (290; smoke:
# 1800, for a loaded CPU).
set -uo pipefail
cd "$(dirname "$0")/.."

smoke=0
out_dir=""
while [ $# -gt 0 ]; do
  case "$1" in
    --smoke) smoke=1 ;;
    --out) out_dir="$2"; shift ;;
    *) echo "gpu_check.sh: unknown argument $1 (expected --smoke, --out DIR)" >&2; exit 2 ;;
  esac
  shift
done
python=${PYTHON:-python3}
out_dir=${out_dir:-${OUT:+$OUT/gpu-check}}
out_dir=${out_dir:-runs/gpu-check}
mkdir -p "$out_dir"
commit=$(git rev-parse --short HEAD 2>/dev/null || cat .whl/commit 2>/dev/null || echo unknown)
export GPU_CHECK_COMMIT=$commit
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 HF_DATASETS_OFFLINE=1 TOKENIZERS_PARALLELISM=false

if [ "$smoke" = 1 ]; then
  export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
  exec timeout "${GPU_CHECK_TIMEOUT:-1800}" "$python" tools/gpu_check.py --smoke --out "$out_dir"
fi

log="$out_dir/gpu_check.log"
say() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$log"; }
if ! ls .whl/wheels/*.whl >/dev/null 2>&1; then
  say "no wheels in .whl/wheels: run 'make gpu-wheels' where there is network and carry .whl"
  exit 1
fi
scratch=$(mktemp -d "${TMPDIR:-/tmp}/plugnav-gpu.XXXXXX")
say "installing $(ls .whl/wheels/*.whl | wc -l) wheels into $scratch/site"
"$python" -m pip install --quiet --no-index --no-deps --no-compile --target "$scratch/site" .whl/wheels/*.whl \
  >>"$log" 2>&1 || { say "pip install of the carried wheels failed (see $log)"; exit 1; }
for deb in .whl/deb/*.deb; do
  [ -f "$deb" ] && dpkg -x "$deb" "$scratch/root"
done
# glvnd's loaders from the Debian packages; NVIDIA's EGL implementation comes with the driver.
export LD_LIBRARY_PATH="$scratch/root/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
vendor=""
for dir in /usr/share/glvnd/egl_vendor.d /etc/glvnd/egl_vendor.d /usr/local/nvidia/share/glvnd/egl_vendor.d; do
  [ -f "$dir/10_nvidia.json" ] && vendor=$dir && break
done
if [ -z "$vendor" ]; then
  vendor="$scratch/egl_vendor.d"
  mkdir -p "$vendor"
  printf '{"file_format_version": "1.0.0", "ICD": {"library_path": "libEGL_nvidia.so.0"}}\n' >"$vendor/10_nvidia.json"
fi
export __EGL_VENDOR_LIBRARY_DIRS=$vendor
for dir in /usr/local/nvidia/lib64 /usr/local/nvidia/lib /usr/lib/x86_64-linux-gnu/nvidia; do
  [ -d "$dir" ] && export LD_LIBRARY_PATH="$LD_LIBRARY_PATH:$dir"
done
say "EGL vendor files: $vendor; nvidia EGL: $(ls /usr/local/nvidia/lib64/libEGL_nvidia.so.0 /usr/lib/x86_64-linux-gnu/libEGL_nvidia.so.0 2>/dev/null | head -1)"
export PYTHONPATH="$PWD/src:$scratch/site"
timeout --signal=TERM --kill-after=10 "${GPU_CHECK_TIMEOUT:-290}" "$python" tools/gpu_check.py --out "$out_dir"
rc=$?
[ "$rc" = 124 ] && say "timed out after ${GPU_CHECK_TIMEOUT:-290} s; $out_dir/gpu_check.json holds the stages that finished"
say "result: $out_dir/gpu_check.json (exit $rc)"
exit "$rc"
