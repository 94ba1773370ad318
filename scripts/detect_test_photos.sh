#!/usr/bin/env bash
# Test images from Debian packages, for tests/detect (cached in $HOLOSCENE_MODELS_DIR/test-photos):
# - darknet: person.jpg (a person seen from behind), dog.jpg (a dog, a bicycle, a truck; no person);
# - sweethome3d: rendered furniture icons (chairs, tables, a desk, sofas, a bed) from its jar.
# Only the .debs are downloaded (apt-get download: nothing is installed). Best effort: without
# apt (or its package lists) the tests that use these images skip and say why. Only the tests
# use them: the container image skips this step (HOLOSCENE_SKIP_TEST_PHOTOS=1).
set -uo pipefail
DEST="${HOLOSCENE_MODELS_DIR:-$HOME/.cache/holoscene/models}/test-photos"
PY=${PYTHON:-python3}
if [ -f "$DEST/person.jpg" ] && [ -f "$DEST/dog.jpg" ] && [ -f "$DEST/sweethome3d/chair.png" ]; then exit 0; fi
SKIPPED="the detector tests that use these photos will skip (nothing else needs them)"
if ! command -v apt-get >/dev/null || ! command -v dpkg-deb >/dev/null; then
  echo "[setup] no apt-get/dpkg-deb to fetch the detector test photos: $SKIPPED"; exit 0
fi
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
cd "$TMP"
if ! apt-get download darknet sweethome3d >/dev/null 2>&1; then
  # apt-get download needs the package lists; updating them needs root
  { apt-get update -qq >/dev/null 2>&1 && apt-get download darknet sweethome3d >/dev/null 2>&1; } \
    || { echo "[setup] could not download the Debian packages darknet and sweethome3d (no package" \
              "lists, no network or not root): $SKIPPED"; exit 0; }
fi
mkdir -p "$DEST/sweethome3d"
dpkg-deb -x darknet_*.deb darknet && dpkg-deb -x sweethome3d_*.deb sh3d \
  && cp darknet/usr/share/darknet/data/person.jpg darknet/usr/share/darknet/data/dog.jpg "$DEST"/ \
  && "$PY" - "$DEST/sweethome3d" sh3d/usr/share/sweethome3d/sweethome3d.jar <<'PYEOF'
import sys, zipfile
dest, jar = sys.argv[1], sys.argv[2]
names = ["armchair", "armchair2", "chair", "chair2", "table", "roundTable", "squareTable", "desk",
         "sofa", "sofa2", "cornerSofa", "bed", "bed140x190"]
with zipfile.ZipFile(jar) as z:
    for n in names:
        with open(f"{dest}/{n}.png", "wb") as fh:
            fh.write(z.read(f"com/eteks/sweethome3d/io/resources/{n}.png"))
PYEOF
[ -f "$DEST/sweethome3d/chair.png" ] && echo "[setup] detector test images in $DEST"
