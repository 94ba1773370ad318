#!/usr/bin/env bash
# The service's interactive API page (/docs): Swagger UI from the npm registry (swagger-ui-dist),
# pinned and checksummed, into service/static/vendor/swagger-ui/ (the bundle, its CSS, the
# favicon and the licence; see scripts/vendor_npm.sh). Without it /docs answers 503.
set -euo pipefail
cd "$(dirname "$0")/.."
exec bash scripts/vendor_npm.sh swagger-ui-dist 5.36.0 \
  685a2b38b5d6eab2dbc096a8596db11cc7409cdb671d2e3bec8f9b017d0d566b swagger-ui \
  package/LICENSE package/NOTICE package/package.json \
  package/swagger-ui-bundle.js package/swagger-ui.css package/favicon-32x32.png
