#!/usr/bin/env bash
# The project's test command (the README names it): installs what the tests need, then
# checks formatting, runs clippy with -D warnings on every target, and runs the whole test
# suite in release mode (one profile, one target dir, shared with the benches) with GPU
# tests required.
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

export AMG_REQUIRE_GPU=1
cargo fmt --all -- --check
cargo clippy --release --workspace --all-targets --locked -- -D warnings
cargo test --release --workspace --locked
