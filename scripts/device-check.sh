#!/usr/bin/env bash
# One command for a machine with a hardware GPU: builds, runs the GPU parity tests (device
# against the CPU reference, GPU required), then the GPU rows of the benches `live`,
# `rbf_predict` and `path_field`, and writes a markdown report of the card and the figures
# to ${OUT:-target/device-check}/report.md (the raw logs beside it). Meant to finish within
# 8 minutes; each stage is timed in the report.
#
#   ./scripts/device-check.sh            # everything
#   AMG_CHECK_SKIP_BENCH=1 ./scripts/...  # build and parity tests only
#
# Vulkan: if `ldconfig -p` lists no libvulkan, unpack the loader first (the device README's
# recipe); wgpu then finds the vendor's driver. A software adapter is refused: this script
# is for hardware figures.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-target/device-check}"
mkdir -p "$out"
report="$out/report.md"
log() { echo "device-check: $*" >&2; }
stage() {
  local name="$1"
  shift
  local t0
  t0=$(date +%s)
  log "$name"
  if "$@" >"$out/$name.log" 2>&1; then
    echo "| $name | ok | $(($(date +%s) - t0)) s |" >>"$out/stages.md"
  else
    echo "| $name | **failed** (see $name.log) | $(($(date +%s) - t0)) s |" >>"$out/stages.md"
    tail -40 "$out/$name.log" >&2
    return 1
  fi
}
: >"$out/stages.md"

export AMG_REQUIRE_GPU=1 NODEVICE_SELECT=1
stage build cargo build --release --locked --all-targets
# The adapter must be hardware: the parity tests accept a software one, a report must not.
stage adapter cargo run --release --locked -- demo --backend gpu --out "$out/demo"
if grep -qiE "llvmpipe|lavapipe|swiftshader|software" "$out/adapter.log"; then
  log "the adapter is a software one; this script reports hardware figures only"
  exit 1
fi
stage parity cargo test --release --locked --test gpu --test session --test movingai --test cli_gpu
if [ "${AMG_CHECK_SKIP_BENCH:-0}" != 1 ]; then
  stage bench_live env AMG_LIVE_GPU=1 AMG_LIVE_CASES=loop AMG_LIVE_SIZES=1024,4096 \
    cargo bench --locked --bench live -- gpu/
  stage bench_rbf_predict cargo bench --locked --bench rbf_predict -- gpu
  stage bench_path_field cargo bench --locked --bench path_field -- field/
fi

{
  echo "# Device check"
  echo
  echo "Commit $(git rev-parse --short HEAD), $(date -u +%Y-%m-%dT%H:%MZ)."
  echo
  echo '## The card'
  echo
  echo '```'
  (nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || echo "nvidia-smi not found")
  grep -h "GPU rows on\|adapter" "$out"/*.log 2>/dev/null | sort -u | head -5 || true
  echo '```'
  echo
  echo '## Stages'
  echo
  echo '| stage | result | wall |'
  echo '|---|---|---|'
  cat "$out/stages.md"
  echo
  echo '## Figures (criterion: the middle value is the estimate)'
  echo
  echo '```'
  for f in "$out"/bench_*.log; do
    [ -e "$f" ] || continue
    grep -E "^[a-z_]+/.*|time:|passes" "$f" | grep -v "Warming\|Collecting\|Analyzing" || true
  done
  echo '```'
} >"$report"
log "report: $report"
