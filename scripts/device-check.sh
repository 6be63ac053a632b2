#!/usr/bin/env bash
# One command for a machine with a hardware GPU: builds, runs the GPU parity tests (device
# against the CPU reference, GPU required), then the GPU rows of the benches `live` (the
# live loop, and the worst case of issue 18: an answer's incremental step on the GPU
# backend against a full recompute), `rbf_predict` and `path_field`, and writes a markdown
# report of the card and the figures to ${OUT:-target/device-check}/report.md (the raw
# logs beside it). Meant to finish within 8 minutes; each stage is timed in the report.
#
#   ./scripts/device-check.sh              # build with cargo here, then everything
#   AMG_CHECK_SKIP_BENCH=1 ./scripts/...   # build and parity tests only
#   ./scripts/device-check.sh --pack DIR   # build here, pack the binaries into DIR ...
#   ./scripts/device-check.sh --from DIR   # ... and run them on a machine without Rust
#   AMG_CHECK_ALLOW_SOFTWARE=1 ...         # on a software adapter (to try the script)
#
# The packed run has no Moving AI data and no `amg` path baked into the CLI tests, so its
# parity stage is the `gpu` tests and the GPU tests of `session`. Vulkan: if `ldconfig -p`
# lists no libvulkan, unpack the loader first (the device README's recipe); wgpu then
# finds the vendor's driver. A software adapter is refused: this script is for hardware
# figures.
set -euo pipefail
cd "$(dirname "$0")/.."
log() { echo "device-check: $*" >&2; }

# The executables cargo builds for `$@` (`--test NAME` / `--bench NAME`), one path a line.
executables() {
  local kind="$1"
  shift
  # `cargo bench` builds with the bench profile and takes no --release.
  local profile=--release
  [ "$kind" = bench ] && profile=""
  cargo "$kind" $profile --locked --no-run --message-format=json "$@" |
    python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable"):
        print(m["target"]["name"], m["executable"])'
}

if [ "${1:-}" = --pack ]; then
  dir="${2:?usage: device-check.sh --pack DIR}"
  mkdir -p "$dir"
  cargo build --release --locked
  cp target/release/amg "$dir/amg"
  git rev-parse --short HEAD >"$dir/COMMIT"
  { executables test --test gpu --test session
    executables bench --bench live --bench rbf_predict --bench path_field; } |
    while read -r name path; do cp "$path" "$dir/$name"; done
  # Stripped and compressed (~4 MB each), to travel within a copy's size limit.
  for f in "$dir"/*; do
    case "$f" in *.xz | */COMMIT) continue ;; esac
    strip "$f" && xz -6 -f "$f"
  done
  log "packed into $dir: $(ls "$dir" | tr '\n' ' ')($(du -sh "$dir" | cut -f1))"
  exit 0
fi
packed=""
if [ "${1:-}" = --from ]; then
  packed="${2:?usage: device-check.sh --from DIR}"
  for f in "$packed"/*.xz; do
    [ -e "$f" ] && xz -d -k -f "$f" && chmod +x "${f%.xz}"
  done
fi

out="${OUT:-target/device-check}"
mkdir -p "$out"
report="$out/report.md"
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

# A bench's GPU rows: `bench NAME FILTER`, by cargo or from the packed binary.
bench() {
  if [ -n "$packed" ]; then
    "$packed/$1" --bench "$2"
  else
    cargo bench --locked --bench "$1" -- "$2"
  fi
}

export AMG_REQUIRE_GPU=1 NODEVICE_SELECT=1
if [ -n "$packed" ]; then
  amg="$packed/amg"
else
  stage build cargo build --release --locked --all-targets
  amg=target/release/amg
fi
# The adapter must be hardware: the parity tests accept a software one, a report must not.
stage adapter "$amg" adapters
if grep -qiE "llvmpipe|lavapipe|swiftshader|software" "$out/adapter.log" &&
  [ "${AMG_CHECK_ALLOW_SOFTWARE:-0}" != 1 ]; then
  log "the adapter is a software one; this script reports hardware figures only"
  exit 1
fi
if [ -n "$packed" ]; then
  stage parity sh -c "'$packed/gpu' && '$packed/session' gpu"
  stage demo "$amg" demo --backend gpu --out "$out/demo"
else
  stage parity cargo test --release --locked --test gpu --test session --test movingai --test cli_gpu
  stage demo "$amg" demo --backend gpu --out "$out/demo"
fi
if [ "${AMG_CHECK_SKIP_BENCH:-0}" != 1 ]; then
  stage bench_live_worst env AMG_LIVE_GPU=1 AMG_LIVE_CPU=0 AMG_LIVE_CASES=worst \
    AMG_LIVE_WORST=1024,4096 bench live worst/gpu
  stage bench_live env AMG_LIVE_GPU=1 AMG_LIVE_CPU=0 AMG_LIVE_CASES=loop \
    AMG_LIVE_SIZES=1024,4096 bench live gpu/
  stage bench_rbf_predict bench rbf_predict gpu
  stage bench_path_field bench path_field field/
fi

{
  echo "# Device check"
  echo
  commit=$(cat "$packed/COMMIT" 2>/dev/null || git rev-parse --short HEAD 2>/dev/null || echo unknown)
  echo "Commit $commit$([ -n "$packed" ] && echo " (packed)"), $(date -u +%Y-%m-%dT%H:%MZ)."
  echo
  echo '## The card'
  echo
  echo '```'
  (nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || echo "nvidia-smi not found")
  cat "$out/adapter.log"
  echo '```'
  echo
  echo '## Stages'
  echo
  echo '| stage | result | wall |'
  echo '|---|---|---|'
  cat "$out/stages.md"
  echo
  echo '## The demo on the GPU'
  echo
  echo '```'
  grep -v "^amg demo:" "$out/demo.log" || true
  echo '```'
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
