#!/usr/bin/env bash
# System set-up for mirrorfield on a fresh Debian 12/13 machine (run as root). Idempotent.
#
#   bash deploy/setup.sh [--extras test]     # installs system packages, .venv, the project; proves rendering
#
# What it does, and why:
#   1. Vulkan loader + Mesa lavapipe >= 24.3 (SAPIEN needs VK_KHR_external_semaphore_fd). Debian 12's own
#      Mesa is 22.3, so there it enables bookworm-backports using the mirror URI of the machine's own
#      apt sources (never a hard-coded host).
#   2. A virtual environment at $MF_VENV (default: .venv in the repository) with the project installed.
#   3. One consistent OpenCV: sapien pulls the GUI build opencv-python; we keep only the headless build.
#   4. Proof: a SAPIEN scene with a camera renders one picture, else stop naming what is missing.
#   5. With the test extra only: Debian's chromium (+ chromium-driver) and tesseract-ocr, for the test that
#      opens `mirrorfield viewer` in a headless browser and reads what it shows (tests/telemetry/).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${MF_VENV:-$here/.venv}
extras=""
while [ $# -gt 0 ]; do
  case "$1" in
    --extras) extras="[$2]"; shift 2 ;;
    *) echo "setup.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done

say() { printf '[setup] %s\n' "$*" >&2; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

[ "$(id -u)" -eq 0 ] || die "run as root (apt-get installs the Vulkan driver)"
[ -r /etc/debian_version ] || die "not a Debian machine (/etc/debian_version missing)"
debian_major=$(cut -d. -f1 < /etc/debian_version)

mesa_version() {
  dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[^0-9.].*$//'
}
mesa_ok() {
  local v; v=$(mesa_version)
  [ -n "$v" ] || return 1
  dpkg --compare-versions "$v" ge 24.3
}

# The mirror URI of the machine's own Debian sources (deb822 or one-line format).
debian_mirror() {
  local uri=""
  if [ -r /etc/apt/sources.list.d/debian.sources ]; then
    uri=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)
  fi
  if [ -z "$uri" ]; then
    uri=$(grep -hE '^deb ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
          | grep -v security | awk '{for (i=2;i<=NF;i++) if ($i ~ /^[a-z]+:\/\//) {print $i; exit}}' | head -n1)
  fi
  printf '%s' "$uri"
}

export DEBIAN_FRONTEND=noninteractive
apt_updated=0
apt_update() { [ $apt_updated -eq 1 ] || { apt-get update -qq; apt_updated=1; }; }

need_pkgs=""
for p in libvulkan1 vulkan-tools python3-venv; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need_pkgs="$need_pkgs $p"
done
if [ -n "$need_pkgs" ]; then
  apt_update
  say "installing$need_pkgs"
  # python3-venv is only needed when the interpreter lacks venv; do not fail on it.
  apt-get install -y -qq --no-install-recommends libvulkan1 vulkan-tools >/dev/null
  python3 -c 'import venv, ensurepip' 2>/dev/null || apt-get install -y -qq python3-venv >/dev/null || true
fi

if [[ "$extras" == *test* ]]; then
  browser_pkgs=""
  for p in chromium chromium-driver tesseract-ocr tesseract-ocr-eng; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || browser_pkgs="$browser_pkgs $p"
  done
  if [ -n "$browser_pkgs" ]; then
    apt_update
    say "installing$browser_pkgs (browser tests)"
    apt-get install -y -qq --no-install-recommends $browser_pkgs >/dev/null
  fi
fi

if ! mesa_ok; then
  if [ "$debian_major" = "12" ]; then
    mirror=$(debian_mirror)
    [ -n "$mirror" ] || die "cannot read a Debian mirror URI from /etc/apt/sources.list* to enable bookworm-backports"
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
      say "enabling bookworm-backports from $mirror"
      cat > /etc/apt/sources.list.d/mirrorfield-backports.sources <<SRC
Types: deb
URIs: $mirror
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
      apt_updated=0
    fi
    apt_update
    say "installing mesa-vulkan-drivers from bookworm-backports"
    apt-get install -y -qq --no-install-recommends -t bookworm-backports mesa-vulkan-drivers >/dev/null
  else
    apt_update
    say "installing mesa-vulkan-drivers"
    apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers >/dev/null
  fi
fi
mesa_ok || die "Mesa lavapipe >= 24.3 is required by SAPIEN; installed mesa-vulkan-drivers is '$(mesa_version)'"
say "mesa-vulkan-drivers $(mesa_version)"

# Python environment.
py=${MF_PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  say "creating virtual environment $venv"
  "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --upgrade pip >/dev/null
say "installing mirrorfield$extras"
"$venv/bin/python" -m pip install -q -e "$here$extras"
# sapien depends on the GUI build opencv-python; two builds sharing the cv2 directory break each other.
if "$venv/bin/python" -m pip show -q opencv-python >/dev/null 2>&1; then
  say "removing opencv-python (GUI build) in favour of opencv-python-headless"
  "$venv/bin/python" -m pip uninstall -q -y opencv-python >/dev/null
  "$venv/bin/python" -m pip install -q --force-reinstall --no-deps \
    "opencv-python-headless==$("$venv/bin/python" -m pip show opencv-python-headless | awk '/^Version:/ {print $2}')"
fi

# Rerun's binaries phone home (anonymous usage analytics) unless told not to; nothing of this stack may reach
# the internet at run time, so the user's rerun configuration says no (idempotent).
"$venv/bin/rerun" analytics disable >/dev/null 2>&1 || say "could not turn rerun's analytics off (rerun analytics disable)"

say "proving the renderer"
"$venv/bin/python" "$here/deploy/check_render.py" || die "SAPIEN could not render; see the message above"
say "ready: $venv"
