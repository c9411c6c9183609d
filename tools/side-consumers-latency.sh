#!/usr/bin/env bash
# The pipeline's capture -> pose latency with the side consumers of issue 18
# on and off, in the same run: `hde run --frames FRAMES` (synthetic, 30 fps)
# without any, with the MCAP recording (`--record`, JPEG at 10 Hz, the
# default), with the live view and a viewer subscribed to every channel
# (`--foxglove`), with the poses on Zenoh and a peer subscribed
# (`[zenoh] enabled`), and with all three; ROUNDS interleaved rounds, so a
# change in the machine's load reaches each alike. Prints one line per run
# (p50 / p99 µs, poses, dropped) and the medians per configuration.
#
#   tools/side-consumers-latency.sh [ROUNDS] [FRAMES]      (after make test)
#
# The viewer is websocket-client from .deps/page-venv (make
# label-page-test), the peer tests/zenoh_peer.py in .deps/zenoh-venv (make
# zenoh-peer). Say the machine and its load with the figures: only the
# ratios of one run compare.
set -euo pipefail
ROUNDS="${1:-3}"
FRAMES="${2:-600}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
HDE="$ROOT/target/release/hde"
VIEWER_PY="$ROOT/.deps/page-venv/bin/python"
PEER_PY="$ROOT/.deps/zenoh-venv/bin/python"
for f in "$HDE" "$VIEWER_PY" "$PEER_PY"; do
  [ -x "$f" ] || { echo "side-consumers-latency: $f is missing (make build label-page-test zenoh-peer)" >&2; exit 1; }
done
work="$(mktemp -d "${TMPDIR:-/tmp}/hde-side.XXXXXX")"
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

cat >"$work/viewer.py" <<'PY'
# A Foxglove viewer: subscribes to every advertised channel and reads all.
import json, sys, time, websocket
url = sys.argv[1]
t0 = time.time()
while True:
    try:
        ws = websocket.create_connection(url, subprotocols=["foxglove.sdk.v1"])
        break
    except OSError:
        if time.time() - t0 > 30:
            sys.exit("viewer: cannot connect")
        time.sleep(0.05)
next_id, got = 1, 0
while True:
    try:
        m = ws.recv()
    except Exception:
        break
    if not isinstance(m, str):
        got += 1
        if got % 50 == 0:
            open(sys.argv[2], "w").write(str(got))
    else:
        v = json.loads(m)
        if v.get("op") == "advertise":
            subs = []
            for c in v["channels"]:
                subs.append({"id": next_id, "channelId": c["id"]})
                next_id += 1
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
PY

run_one() { # NAME ROUND
  local name="$1" round="$2" cfg="$work/$1.toml" args=() port zport pid_v="" pid_p=""
  printf '[instance]\nprefix = "side_%s_%s_%s"\niceoryx2_prefix = "hdeside%s_"\n' "$name" "$round" "$$" "$$" >"$cfg"
  case "$name" in
    record) args=(--record "$work/run-$round.mcap") ;;
    live) port="$(free_port)"; args=(--foxglove "127.0.0.1:$port") ;;
    zenoh) zport="$(free_port)" ;;
    all) port="$(free_port)"; zport="$(free_port)"; args=(--record "$work/run-$round.mcap" --foxglove "127.0.0.1:$port") ;;
  esac
  if [ -n "${zport:-}" ]; then
    printf '[zenoh]\nenabled = true\nlisten = ["tcp/127.0.0.1:%s"]\nconnect = []\n' "$zport" >>"$cfg"
    "$PEER_PY" "$ROOT/tests/zenoh_peer.py" --connect "tcp/127.0.0.1:$zport" --out "$work/peer.json" --timeout 300 >/dev/null 2>&1 &
    pid_p=$!
  fi
  "$HDE" run --quiet --frames "$FRAMES" --config "$cfg" "${args[@]}" >"$work/out.json" 2>"$work/err.log" &
  local pid_h=$!
  if [ -n "${port:-}" ]; then
    echo 0 >"$work/viewer.count"
    "$VIEWER_PY" "$work/viewer.py" "ws://127.0.0.1:$port" "$work/viewer.count" >/dev/null 2>&1 &
    pid_v=$!
  fi
  wait "$pid_h" || { echo "side-consumers-latency: $name failed:"; tail -5 "$work/err.log"; exit 1; }
  [ -n "$pid_v" ] && { kill "$pid_v" 2>/dev/null || true; wait "$pid_v" 2>/dev/null || true; }
  local seen="-"
  if [ -n "$pid_p" ]; then # the peer ends once the bridge's token is gone
    for _ in $(seq 100); do kill -0 "$pid_p" 2>/dev/null || break; sleep 0.2; done
    kill "$pid_p" 2>/dev/null || true; wait "$pid_p" 2>/dev/null || true
    seen="$(python3 -c 'import json,sys; print(len(json.load(open(sys.argv[1]))["samples"]))' "$work/peer.json" 2>/dev/null || echo '?')"
  fi
  local viewed="-"
  [ -n "$pid_v" ] && viewed="$(cat "$work/viewer.count")"
  rm -f "$work/run-$round.mcap" "$work/peer.json"
  python3 - "$name" "$round" "$(tail -n 1 "$work/out.json")" "$(cut -d' ' -f1 /proc/loadavg)" "$viewed" "$seen" <<'PY'
import json, sys
name, rnd, line, load, viewed, seen = sys.argv[1:]
s = json.loads(line)
l = s["latency_us"]
print(f"{rnd} {name:7s} p50 {l['p50']:8.0f} p99 {l['p99']:8.0f} poses {s['poses']} dropped {s['dropped']} "
      f"viewer-messages {viewed} zenoh-peer-samples {seen} load {load}")
PY
}

echo "$(nproc) CPUs: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2-)"
for ((r = 1; r <= ROUNDS; r++)); do
  for name in off record live zenoh all; do
    run_one "$name" "$r" | tee -a "$work/lines"
  done
done
echo "medians over the rounds (p50 / p99 µs):"
python3 - "$work/lines" <<'PY'
import statistics, sys
rows = {}
for line in open(sys.argv[1]):
    f = line.split()
    rows.setdefault(f[1], []).append((float(f[3]), float(f[5])))
base = statistics.median(p for p, _ in rows["off"])
for name, v in rows.items():
    p50 = statistics.median(p for p, _ in v)
    p99 = statistics.median(q for _, q in v)
    print(f"  {name:7s} {p50:8.0f} / {p99:8.0f}   x off {p50 / base:.2f}")
PY
rm -f /dev/shm/hdeside$$_*.global_mgmt
