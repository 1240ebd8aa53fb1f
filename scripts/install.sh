#!/usr/bin/env bash
# Everything a fresh machine needs: the Debian toolchain for the firmware's
# host and AVR builds (when we are root and apt-get exists), then ballplate.
#   scripts/install.sh        runtime install
#   scripts/install.sh --dev  plus the test tools
set -euo pipefail
cd "$(dirname "$0")/.."
extra=""
if [[ "${1:-}" == "--dev" ]]; then extra="[dev]"; fi
if command -v apt-get >/dev/null 2>&1 && [[ "$(id -u)" == "0" ]]; then
  need=()
  for pkg in g++ make gcc-avr avr-libc arduino-core-avr arduino-mk simavr libsimavr-dev libsimavrparts1 socat; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
  done
  if ((${#need[@]})); then
    echo "installing Debian packages: ${need[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  fi
fi
python3 -m pip install -q --disable-pip-version-check -e ".${extra}"
