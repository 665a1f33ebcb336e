#!/usr/bin/env bash
# Installs what building lams needs beyond Rust: pkg-config and libudev's headers (for gamepad
# support through gilrs), and a font for the text in `lams report`'s PNG figure. Does nothing
# when they are already there.
set -euo pipefail
font=/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf
if command -v pkg-config >/dev/null 2>&1 && pkg-config --exists libudev 2>/dev/null && [ -f "$font" ]; then
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "lams needs pkg-config and libudev's development files (libudev-dev / systemd-devel)." >&2
  echo "Install them with your package manager, or build without gamepad support:" >&2
  echo "  cargo run --release --no-default-features" >&2
  exit 1
fi
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
echo "Installing pkg-config, libudev-dev (gamepad support) and fonts-dejavu-core (report figures)..." >&2
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq libudev-dev pkg-config fonts-dejavu-core >/dev/null
