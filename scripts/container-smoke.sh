#!/usr/bin/env bash
# Container smoke test (too slow for CI; run by hand): build the image with podman, run it on
# 127.0.0.1, wait for /readyz, submit one job, check its result and report, remove the container.
# Prints the build time, the image size and the job's timings.
#
# Follows docs/container.md (no Docker engine, no registry): a base image made with
# debootstrap, vfs storage, runc, --network host, the CA bundle and pip's find-links directory
# (the CPU torch wheel) mounted into the build. Needs root and: apt-get install podman runc
# debootstrap.
#
#   PORT=18000                   port of the container (host network)
#   IMAGE=localhost/holoscene:smoke   BASE_IMAGE=localhost/holoscene-base:bookworm
#   KEEP_IMAGE=1                 keep the built image (default: removed at the end)
set -euo pipefail
cd "$(dirname "$0")/.."
PORT=${PORT:-18000}
IMAGE=${IMAGE:-localhost/holoscene:smoke}
BASE_IMAGE=${BASE_IMAGE:-localhost/holoscene-base:bookworm}
PODMAN=(podman --storage-driver vfs --cgroup-manager cgroupfs --runtime runc)
URL="http://127.0.0.1:$PORT"
WORK=$(mktemp -d)
CID=""

cleanup() {
  if [ -n "$CID" ]; then
    "${PODMAN[@]}" logs "$CID" > "$WORK/container.log" 2>&1 || true
    "${PODMAN[@]}" rm -f "$CID" >/dev/null 2>&1 || true
    echo "[smoke] container removed (its log: $WORK/container.log)"
  fi
  if [ "${KEEP_IMAGE:-0}" != "1" ]; then
    "${PODMAN[@]}" rmi -f "$IMAGE" >/dev/null 2>&1 || true
  fi
}
trap cleanup EXIT

for tool in podman runc debootstrap curl; do
  command -v "$tool" >/dev/null || { echo "[smoke] missing $tool (apt-get install podman runc debootstrap curl)" >&2; exit 1; }
done

# 1. podman's default rlimits are refused here: an empty default_ulimits list.
CONF=/etc/containers/containers.conf
if [ ! -f "$CONF" ]; then
  mkdir -p /etc/containers
  printf '[containers]\ndefault_ulimits = []\n' > "$CONF"
elif ! grep -q '^default_ulimits' "$CONF"; then
  if grep -q '^\[containers\]' "$CONF"; then
    sed -i 's/^\[containers\]$/[containers]\ndefault_ulimits = []/' "$CONF"
  else
    printf '\n[containers]\ndefault_ulimits = []\n' >> "$CONF"
  fi
fi

# 2. The base image, made once with debootstrap from the mirror apt uses.
if ! "${PODMAN[@]}" image exists "$BASE_IMAGE"; then
  MIRROR=$( { cat /etc/apt/sources.list.d/*.sources /etc/apt/sources.list 2>/dev/null || true; } \
    | grep -E '^(URIs:|deb )' | grep -oE 'https?://[^ ]+/debian/?( |$)' | head -1 | tr -d ' ' || true)
  MIRROR=${MIRROR:-http://deb.debian.org/debian}
  echo "[smoke] base image $BASE_IMAGE from debootstrap ($MIRROR)"
  ROOTFS="$WORK/rootfs"
  debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
    bookworm "$ROOTFS" "$MIRROR" > "$WORK/debootstrap.log" 2>&1
  tar -C "$ROOTFS" -c . | "${PODMAN[@]}" import - "$BASE_IMAGE" >/dev/null
  rm -rf "$ROOTFS"
fi

# 3. Build (docker format: an OCI image drops HEALTHCHECK), with the host's CA bundle and pip's
# find-links directory (the CPU torch wheel) mounted read-only.
FIND_LINKS=$(pip config get global.find-links 2>/dev/null || true)
MOUNTS=(-v /etc/ssl/certs:/etc/ssl/certs:ro)
if [ -n "$FIND_LINKS" ] && [ -d "$FIND_LINKS" ]; then
  MOUNTS+=(-v "$FIND_LINKS:$FIND_LINKS:ro")
fi
echo "[smoke] building $IMAGE (log: $WORK/build.log)"
T0=$(date +%s)
if ! "${PODMAN[@]}" build --format docker --pull=never --network host "${MOUNTS[@]}" \
     --build-arg BASE="$BASE_IMAGE" --build-arg PIP_FIND_LINKS="$FIND_LINKS" \
     --build-arg PIP_EXTRA_INDEX_URL= -t "$IMAGE" . > "$WORK/build.log" 2>&1; then
  tail -40 "$WORK/build.log"
  echo "[smoke] FAIL: build" >&2
  exit 1
fi
BUILD_S=$(( $(date +%s) - T0 ))
SIZE_MB=$(( $("${PODMAN[@]}" image inspect "$IMAGE" --format '{{.Size}}') / 1000000 ))
echo "[smoke] build: ${BUILD_S} s; image size: ${SIZE_MB} MB"

# 4. Run on 127.0.0.1 (host network) and wait for /readyz.
T0=$(date +%s)
CID=$("${PODMAN[@]}" run -d --network host -e HOLOSCENE_HOST=127.0.0.1 -e HOLOSCENE_PORT="$PORT" \
      -e HOLOSCENE_WORKERS=1 "$IMAGE")
for _ in $(seq 1 300); do
  curl -sf "$URL/readyz" > "$WORK/readyz.json" 2>/dev/null && break
  sleep 1
done
curl -sf "$URL/readyz" > "$WORK/readyz.json" || { echo "[smoke] FAIL: never ready" >&2; exit 1; }
echo "[smoke] ready after $(( $(date +%s) - T0 )) s: $(cat "$WORK/readyz.json")"
"${PODMAN[@]}" healthcheck run "$CID" >/dev/null && echo "[smoke] HEALTHCHECK: healthy"
"${PODMAN[@]}" exec "$CID" id -un | grep -qx app && echo "[smoke] runs as user app (non-root)"
curl -sf "$URL/docs" | grep -q "/static/vendor/swagger-ui/swagger-ui-bundle.js" \
  || { echo "[smoke] FAIL: /docs does not serve the image's own Swagger UI" >&2; exit 1; }
echo "[smoke] /docs: Swagger UI from the image's own files"

# 5. One job, waited for; its result and report.
T0=$(date +%s.%N)
CODE=$(curl -s -o "$WORK/job.json" -w '%{http_code}' -F detections=@examples/standing.json \
       "$URL/v1/reconstructions?wait=120")
[ "$CODE" = 200 ] || { echo "[smoke] FAIL: submission answered $CODE: $(cat "$WORK/job.json")" >&2; exit 1; }
JOB_S=$(python3 -c "import time; print(round(time.time() - $T0, 1))")
python3 - "$WORK/job.json" "$JOB_S" <<'PYEOF'
import json, sys
job = json.load(open(sys.argv[1]))
assert job["status"] == "done", job
person = job["result"]["people"][0]
assert person["status"] == "fitted", person
print(f"[smoke] job {job['id']}: done in {sys.argv[2]} s (client side); timings (s):",
      json.dumps({k: round(v, 2) for k, v in job["timings"].items()}))
PYEOF
ID=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['id'])" "$WORK/job.json")
curl -sf "$URL/v1/reconstructions/$ID/result" > "$WORK/result.json"
python3 - "$WORK/result.json" <<'PYEOF'
import json, math, sys
r = json.load(open(sys.argv[1]))  # holoscene.reconstruct.result_json's fields
fitted = [p for p in r["people"] if p["status"] == "fitted"]
assert fitted, r["people"]
cam = r["camera"]
print(f"[smoke] result.json: {len(fitted)} person(s) fitted ({fitted[0]['num_vertices']} vertices), "
      f"{len(r['objects'])} object(s), camera pitch {math.degrees(cam['pitch']):.1f} deg, "
      f"roll {math.degrees(cam['roll']):.1f} deg, floor_y {r['floor']['floor_y']:.2f} m")
PYEOF
curl -sf -o "$WORK/scene.glb" "$URL/v1/reconstructions/$ID/scene.glb"
CODE=$(curl -s -o "$WORK/report.json" -w '%{http_code}' "$URL/v1/reconstructions/$ID/report")
if [ "$CODE" = 200 ]; then
  echo "[smoke] job report: $(python3 -c "import json; r = json.load(open('$WORK/report.json')); print('plausible', r['plausible'], 'max penetration', r['max_penetration_mm'], 'mm')")"
else
  echo "[smoke] the job wrote no report ($CODE): checking its scene through /v1/plausibility"
  curl -sf -F scene=@"$WORK/scene.glb" -F floor_y=-5 -F 'config={"body_decomposition": "hull"}' \
    "$URL/v1/plausibility" > "$WORK/report.json"
  python3 -c "import json; r = json.load(open('$WORK/report.json')); print('[smoke] report: plausible', r['plausible'], '; meshes', [m['name'] for m in r['meshes']], '; timings', r['timings_s'])"
fi
# 6. A photo alone: the built-in detectors (models fetched at build time) find the person.
if python3 -c "import skimage" 2>/dev/null; then
  python3 -c "from skimage import data; from PIL import Image; Image.fromarray(data.astronaut()).save('$WORK/photo.jpg')"
  CODE=$(curl -s -o "$WORK/photo.json" -w '%{http_code}' -F image=@"$WORK/photo.jpg" \
         "$URL/v1/reconstructions?wait=120")
  [ "$CODE" = 200 ] || { echo "[smoke] FAIL: photo job answered $CODE: $(cat "$WORK/photo.json")" >&2; exit 1; }
  python3 - "$WORK/photo.json" <<'PYEOF'
import json, sys
job = json.load(open(sys.argv[1]))
assert job["status"] == "done", job
fitted = [p for p in job["result"]["people"] if p["status"] == "fitted"]
assert fitted, job["result"]["people"]
print(f"[smoke] photo job (built-in detectors): {len(fitted)} person fitted; timings (s):",
      json.dumps({k: round(v, 2) for k, v in job["timings"].items()}))
PYEOF
fi
echo "[smoke] OK"
