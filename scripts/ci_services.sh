#!/usr/bin/env bash
# What the study-server tests need beyond pip: Debian's chromium + chromium-driver (the
# browser test; never a driver that downloads its own browser) and PostgreSQL (the --db
# tests and benchmark), and iproute2 (`ip netns`: the two-host Ray cluster test). Idempotent: installs only what is missing. Called by .ci/run.
set -euo pipefail
need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
[ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
command -v initdb >/dev/null 2>&1 || ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || need+=(postgresql)
command -v ip >/dev/null 2>&1 || need+=(iproute2)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
echo "ci services: chromium $(/usr/bin/chromium --version 2>/dev/null | head -1 || echo missing); postgresql $(ls -d /usr/lib/postgresql/*/ 2>/dev/null | head -1 || echo missing)"
