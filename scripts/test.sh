#!/usr/bin/env bash
# The project's test command (the README names it): installs what the tests need, then
# checks formatting, runs clippy with -D warnings on every target, and runs the whole test
# suite in release mode (one profile, one target dir, shared with the benches) with GPU
# tests, the shared data and the Python readers required.
set -euo pipefail
cd "$(dirname "$0")/.."

# GPU tests run on Mesa's software Vulkan driver (lavapipe) where no Vulkan driver exists.
have_vulkan_icd() {
  compgen -G "/usr/share/vulkan/icd.d/*.json" >/dev/null || compgen -G "/etc/vulkan/icd.d/*.json" >/dev/null
}
if ! have_vulkan_icd; then
  echo "test.sh: no Vulkan driver found; installing Mesa's software driver (mesa-vulkan-drivers)"
  if command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq && apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null \
      || echo "test.sh: warning: could not install mesa-vulkan-drivers; GPU tests will fail" >&2
  else
    echo "test.sh: warning: no apt-get; install a Vulkan driver (Mesa's lavapipe) by hand" >&2
  fi
fi

# Outside readers (Pillow, NumPy) for the files amg writes and the ROS 2 oracles (cyclonedds,
# rosbags), in a venv of the tests' own.
venv=target/oracle-venv
if ! "$venv/bin/python" -c "import PIL, numpy, cyclonedds, rosbags, sklearn, pytest, dask.distributed, matplotlib, maturin" >/dev/null 2>&1; then
  echo "test.sh: installing the tests' Python readers into $venv (tests/oracles/requirements.txt)"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/oracles/requirements.txt
fi
export AMG_PYTHON="$PWD/$venv/bin/python"

# GPU tests, the shared data (../shared/data) and the outside readers are required: a test
# that lacks one fails instead of skipping.
export AMG_REQUIRE_GPU=1
export AMG_REQUIRE_DATA=1
# The GPU tests open devices in-process: switch off Mesa's device-select layer there as
# the amg binary does for itself (it prints "XDG_RUNTIME_DIR is invalid" where there is no
# display). tests/cli_gpu.rs clears this again to check the binary's own switch.
export NODEVICE_SELECT=1
cargo fmt --all -- --check
# Every feature: `ros` (the ROS 2 node on RustDDS) is built, linted and tested too.
cargo clippy --release --workspace --all-targets --all-features --locked -- -D warnings
# The engine as a library user gets it without its default `gpu` feature: linted alone
# (tests/engine_alone.rs builds and runs a program on it).
cargo clippy --release -p amg-engine --no-default-features --all-targets --locked -- -D warnings
# The API docs build without a warning (broken links among them).
RUSTDOCFLAGS="-D warnings" cargo doc --release --workspace --all-features --no-deps --locked
cargo test --release --workspace --all-features --locked
# `ros-humble` (the node for ROS 2 Humble) alone: with every feature Jazzy's wins, so it is
# checked (type-checked and linted) by itself.
cargo clippy --release --locked --features ros-humble -- -D warnings
# The crowd replay, short (one scene, three pairs, one pass of the search): the whole
# example end to end, as its README section runs it in full.
cargo run --release --all-features --locked --example crowd_replay -- \
  --data ../shared/data/crowds --scenes zara01 --short --quiet --out target/replay-short
# amg from Python: the package built from python/ into the tests' venv (maturin, the venv's
# own, as pip's build backend), then its tests: scikit-learn, the CLI, threads, Dask.
PATH="$PWD/$venv/bin:$PATH" "$venv/bin/pip" install --quiet --disable-pip-version-check \
  --no-build-isolation ./python
AMG_BIN="$(cd "${CARGO_TARGET_DIR:-target}" && pwd)/release/amg" \
  "$venv/bin/python" -m pytest -q -p no:cacheprovider python/tests
