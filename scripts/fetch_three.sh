#!/usr/bin/env bash
# The viewer's renderer: three.js from the npm registry, pinned and checksummed, into
# service/static/vendor/three/ (only the files the viewer imports; see scripts/vendor_npm.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
exec bash scripts/vendor_npm.sh three 0.187.0 \
  ff540832ded0cfe919764d24a3d88f3e2a05f23303f876423e4f893841e90728 three \
  package/LICENSE package/package.json \
  package/build/three.module.js package/build/three.core.js \
  package/examples/jsm/loaders/GLTFLoader.js package/examples/jsm/controls/OrbitControls.js \
  package/examples/jsm/utils
