#!/usr/bin/env bash
# Set-up of the rendered-image benchmark only (benchmarks/render_scenes.py): Blender (Cycles on
# the CPU) and Sweet Home 3D's furniture libraries from Debian's packages. The product does not
# need either: scripts/setup.sh installs neither.
#
#   as root on Debian/Ubuntu:  bash scripts/setup_benchmarks.sh
#   SH3D_FURNITURE_DIR=...     where render_scenes.py finds the *.sh3f libraries
#                              (default /usr/share/sweethome3d/furniture)
set -euo pipefail
if command -v blender >/dev/null 2>&1 && [ -f /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f ]; then
  echo "[setup_benchmarks] blender and sweethome3d-furniture: already installed"
  exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "[setup_benchmarks] needs root and apt-get: apt-get install blender sweethome3d-furniture" >&2
  exit 1
fi
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq blender sweethome3d-furniture >/dev/null
echo "[setup_benchmarks] $(blender --version 2>/dev/null | head -1); furniture libraries:" \
  "$(ls /usr/share/sweethome3d/furniture/*.sh3f | xargs -n1 basename | tr '\n' ' ')"
