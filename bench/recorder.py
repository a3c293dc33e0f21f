"""The recorder's loss under a 10-minute-equivalent burst of camera frames and telemetry.

    python bench/recorder.py --seeds 0-0 --out recorder.json
    python bench/recorder.py --seeds 0-2 --minutes 10 --speedup 0 --out recorder.json
    python bench/recorder.py --seeds 0-4 --minutes 0 --kill-after-s 3.4 --out recorder_kill.json

What one run does (all real processes on loopback: a router, ``python -m recorder record`` with its
default settings, and a publisher):
- "10-minute-equivalent" means the message set of ``--minutes`` (10) minutes of a lab run: two
  640x480x3 raw rgb8 frames at 10 Hz each (``lab/bench/cam0/frame``, ``lab/bench/cam1/frame``;
  921,600-byte payloads, JSON header in the attachment) plus 200 Hz ``Heartbeat`` telemetry on
  ``lab/heartbeat/state/beat``: 12,000 frames (11.06 GB) and 120,000 telemetry messages. They are
  published in their real interleaved order, ``--speedup`` times faster than real time (0, the
  default: as fast as BLOCK congestion control lets them go, i.e. the recorder sets the pace).
- Every key is published with BLOCK congestion control (lossy=False), so a message that does not
  reach the file is the recorder's loss, not the publisher's.
- The recorder is told ``--max-messages <published>``; if it has not got them all 30 s after the
  publisher finished, it is stopped with SIGINT and whatever is missing counts as lost.
- Frames are synthetic but compressible like renders: a seeded gradient with seeded boxes and a
  moving square per frame (no sensor noise); the compression ratio is reported.
Failures (a process that crashed or hung) are counted, never skipped.

Kill (``--kill-after-s S``, 0 by default: off): per seed, a second run sends only the 200 Hz telemetry
in real time (about 20 kB/s, so the 256 KiB chunk never fills and only the 0.5 s timer flush saves
anything: the worst case for a kill) to a recorder with its default settings, kills it with SIGKILL
S seconds in, runs ``recover`` and reads what it saved. Reported: the messages sent before the kill
and not recovered (``kill_lost``), how long before the kill the first of them was sent
(``kill_loss_s``: the test's "everything older than 1 s is kept"), and whether what was recovered is
exactly the first messages sent, in order. A run that fails to recover, or recovers anything else,
is a failure. ``--minutes 0`` runs only the kill runs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import markdown_table, parse_seeds, write_report  # noqa: E402

W, H = 640, 480
FRAME_HZ, TELEMETRY_HZ, CAMERAS = 10, 200, 2
CAM_KEYS = tuple(f"lab/bench/cam{i}/frame" for i in range(CAMERAS))
TELEMETRY_KEY = "lab/heartbeat/state/beat"
GRACE_S = 30.0


def _seeds(text: str) -> list[int]:
    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A (H, W, 3) uint8 synthetic camera image: a gradient and a few flat boxes."""
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([(x * 255 // W), (y * 255 // H), ((x + y) * 255 // (W + H))], axis=-1).astype(np.uint8)
    for _ in range(12):
        x0, y0 = int(rng.integers(0, W - 80)), int(rng.integers(0, H - 80))
        img[y0:y0 + int(rng.integers(20, 80)), x0:x0 + int(rng.integers(20, 80))] = rng.integers(0, 256, 3)
    return img


def schedule(minutes: float) -> list[tuple[float, int, int]]:
    """(t_s, stream, index) of every message of ``minutes`` of recording, in time order.
    stream -1 is telemetry, 0..CAMERAS-1 a camera."""
    dur = minutes * 60.0
    ev = [(i / TELEMETRY_HZ, -1, i) for i in range(int(round(dur * TELEMETRY_HZ)))]
    for c in range(CAMERAS):
        ev += [(i / FRAME_HZ + c * 0.5 / FRAME_HZ, c, i) for i in range(int(round(dur * FRAME_HZ)))]
    ev.sort()
    return ev


def _matching(pub: Any) -> bool:
    return bool(pub.matching_status.matching)  # a MatchingStatus at run time; the 1.10 stubs say bool


def publish(endpoint: str, seed: int, minutes: float, speedup: float) -> dict[str, Any]:
    """The publisher process: sends the schedule, returns counts and bytes per key."""
    import msgspec
    import zenoh

    from schemas.base import Header, Heartbeat

    rng = np.random.default_rng(seed)
    scenes = [_scene(rng) for _ in range(CAMERAS)]
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    counts = {k: 0 for k in (*CAM_KEYS, TELEMETRY_KEY)}
    nbytes = dict.fromkeys(counts, 0)
    enc = msgspec.json.Encoder()
    with zenoh.open(c) as s:
        block = zenoh.CongestionControl.BLOCK
        cams = [s.declare_publisher(k, encoding="image/raw;rgb8", congestion_control=block) for k in CAM_KEYS]
        tel = s.declare_publisher(TELEMETRY_KEY, encoding="application/json;Heartbeat@1", congestion_control=block)
        deadline = time.monotonic() + 20
        while not all(_matching(p) for p in (*cams, tel)):
            if time.monotonic() > deadline:
                raise SystemExit("publisher: no recorder subscription appeared within 20 s")
            time.sleep(0.005)
        t0 = time.monotonic()
        for t, stream, i in schedule(minutes):
            if speedup > 0:
                delay = t0 + t / speedup - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            stamp = int(t * 1e9)
            if stream < 0:
                data = enc.encode(Heartbeat(header=Header(stamp_ns=stamp), seq=i, wall_time_ns=time.time_ns()))
                tel.put(data)
                key = TELEMETRY_KEY
            else:
                img = scenes[stream].copy()
                x0, y0 = (i * 7) % (W - 40), (i * 3) % (H - 40)
                img[y0:y0 + 40, x0:x0 + 40] = (255, 255, 255)
                data = img.tobytes()
                header = json.dumps({"header": {"stamp_ns": stamp}, "seq": i, "width": W, "height": H,
                                     "encoding": "rgb8"}).encode()
                cams[stream].put(data, attachment=header)
                key = CAM_KEYS[stream]
            counts[key] += 1
            nbytes[key] += len(data)
        pub_s = time.monotonic() - t0
        time.sleep(0.5)  # let the last BLOCK puts leave before the session closes
    return {"published": counts, "bytes": nbytes, "publish_s": pub_s}


def run_one(seed: int, minutes: float, speedup: float, workdir: Path) -> dict[str, Any]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")},
           "AUTOCHEM_ZENOH_ENDPOINT": endpoint, "AUTOCHEM_ROUTER_LISTEN": endpoint, "PYTHONUNBUFFERED": "1",
           "AUTOCHEM_BUS_INSECURE": "1"}  # an open router on loopback: this measures the recorder
    out = workdir / f"seed{seed}.mcap"
    total = len(schedule(minutes))
    row: dict[str, Any] = {"seed": seed, "published": 0, "recorded": 0, "lost": 0, "failed": False, "note": ""}
    router = subprocess.Popen([sys.executable, "-m", "services.router"], cwd=REPO, env=env,
                              stderr=subprocess.DEVNULL)
    rec = None
    try:
        time.sleep(0.5)
        rec_log = open(workdir / f"seed{seed}.record.log", "w+")
        rec = subprocess.Popen([sys.executable, "-m", "recorder", "record", "--out", str(out),
                                "--max-messages", str(total), "--progress-s", "5"],
                               cwd=REPO, env=env, stderr=rec_log)
        t0 = time.monotonic()
        pub = subprocess.run([sys.executable, __file__, "_publish", endpoint, str(seed), str(minutes),
                              str(speedup)], cwd=REPO, env=env, capture_output=True, text=True,
                             timeout=3600)
        if pub.returncode != 0:
            row.update(failed=True, note=f"publisher rc {pub.returncode}: {pub.stderr.strip()[-300:]}")
            return row
        p = json.loads(pub.stdout.strip().splitlines()[-1])
        row["published"] = sum(p["published"].values())
        try:
            rec.wait(GRACE_S)
        except subprocess.TimeoutExpired:
            rec.send_signal(signal.SIGINT)
            row["note"] = f"recorder did not reach {total} messages within {GRACE_S:.0f} s; stopped"
            try:
                rec.wait(60)
            except subprocess.TimeoutExpired:
                rec.kill()
                row.update(failed=True, note="recorder hung on SIGINT; killed")
        wall = time.monotonic() - t0
        if rec.returncode not in (0, None) and not row["failed"]:
            row.update(failed=True, note=f"recorder rc {rec.returncode}")
        rec_log.seek(0)
        log = rec_log.read()
        m = re.search(r"peak backlog ([\d.]+ \w+)", log)
        fixed = out
        info = subprocess.run([sys.executable, "-m", "recorder", "info", str(out), "--json"], cwd=REPO,
                              capture_output=True, text=True, timeout=600)
        if info.returncode != 0 and out.exists():  # a crashed recorder: count what recover can save
            fixed = workdir / f"seed{seed}.fixed.mcap"
            subprocess.run([sys.executable, "-m", "recorder", "recover", str(out), str(fixed), "--force"],
                           cwd=REPO, capture_output=True, timeout=600)
            info = subprocess.run([sys.executable, "-m", "recorder", "info", str(fixed), "--json"], cwd=REPO,
                                  capture_output=True, text=True, timeout=600)
        per_key = {k: 0 for k in p["published"]}
        if info.returncode == 0:
            for ch in json.loads(info.stdout)["channels"]:
                if ch["part"] == "payload" and ch["key"] in per_key:
                    per_key[ch["key"]] += ch["count"]
        row["recorded"] = sum(per_key.values())
        row["lost"] = sum(max(p["published"][k] - per_key[k], 0) for k in per_key)
        row["duplicated"] = sum(max(per_key[k] - p["published"][k], 0) for k in per_key)
        mb = sum(p["bytes"].values()) / 1e6
        size = fixed.stat().st_size if fixed.exists() else 0
        row.update(wall_s=round(wall, 2), publish_s=round(p["publish_s"], 2), payload_mb=round(mb, 1),
                   mb_per_s=round(mb / wall, 1), file_mb=round(size / 1e6, 1),
                   compression=round(mb * 1e6 / size, 2) if size else 0.0,
                   speedup_achieved=round(minutes * 60 / wall, 2), peak_backlog=m.group(1) if m else "?",
                   per_key_lost={k: p["published"][k] - per_key[k] for k in per_key})
        return row
    except subprocess.TimeoutExpired as exc:
        row.update(failed=True, note=f"timed out: {exc.cmd[2] if len(exc.cmd) > 2 else exc.cmd}")
        return row
    finally:
        _stop_and_clean((rec, router), workdir, f"seed{seed}*.mcap")


def _stop_and_clean(procs: tuple[subprocess.Popen[bytes] | None, ...], workdir: Path, pattern: str) -> None:
    """Stop each process still running (SIGINT, then SIGKILL after 10 s) and delete its files."""
    for proc in procs:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    for f in workdir.glob(pattern):
        f.unlink()


def run_kill(seed: int, kill_after_s: float, workdir: Path) -> dict[str, Any]:
    """The kill run of one seed (module docstring): telemetry in real time, SIGKILL, recover."""
    import msgspec
    import zenoh

    from recorder.mcapio import Scan
    from schemas.base import Header, Heartbeat

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("AUTOCHEM_")},
           "AUTOCHEM_ZENOH_ENDPOINT": endpoint, "AUTOCHEM_ROUTER_LISTEN": endpoint, "PYTHONUNBUFFERED": "1",
           "AUTOCHEM_BUS_INSECURE": "1"}  # an open router on loopback: this measures the recorder
    out, fixed = workdir / f"kill{seed}.mcap", workdir / f"kill{seed}.fixed.mcap"
    row: dict[str, Any] = {"seed": seed, "kill_after_s": kill_after_s, "sent_before_kill": 0, "recovered": 0,
                           "kill_lost": 0, "kill_loss_s": 0.0, "in_order": False, "failed": False, "note": ""}
    router = subprocess.Popen([sys.executable, "-m", "services.router"], cwd=REPO, env=env,
                              stderr=subprocess.DEVNULL)
    rec = None
    try:
        time.sleep(0.5)
        rec = subprocess.Popen([sys.executable, "-m", "recorder", "record", "--out", str(out), "--progress-s", "0"],
                               cwd=REPO, env=env, stderr=subprocess.DEVNULL)
        c = zenoh.Config()
        c.insert_json5("mode", '"client"')
        c.insert_json5("connect/endpoints", json.dumps([endpoint]))
        c.insert_json5("scouting/multicast/enabled", "false")
        enc = msgspec.json.Encoder()
        sent_ns: list[int] = []
        kill_ns = 0
        rng = np.random.default_rng(seed)
        with zenoh.open(c) as s:
            tel = s.declare_publisher(TELEMETRY_KEY, encoding="application/json;Heartbeat@1",
                                      congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = time.monotonic() + 20
            while not _matching(tel):
                if time.monotonic() > deadline:
                    raise RuntimeError("no recorder subscription appeared within 20 s")
                time.sleep(0.005)
            # start at a seeded phase of the recorder's 0.5 s flush timer
            time.sleep(float(rng.uniform(0.0, 0.5)))
            t0 = time.monotonic()
            i = 0
            while time.monotonic() - t0 < kill_after_s + 0.3:  # a little past the kill: some are on their way
                if kill_ns == 0 and time.monotonic() - t0 >= kill_after_s:
                    rec.kill()
                    kill_ns = time.time_ns()
                sent_ns.append(time.time_ns())
                tel.put(enc.encode(Heartbeat(header=Header(stamp_ns=i), seq=i, wall_time_ns=sent_ns[-1])))
                i += 1
                time.sleep(max(t0 + i / TELEMETRY_HZ - time.monotonic(), 0.0))
        rec.wait(10)
        r = subprocess.run([sys.executable, "-m", "recorder", "recover", str(out), str(fixed), "--force"], cwd=REPO,
                           capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            row.update(failed=True, note=f"recover rc {r.returncode}: {r.stderr.strip()[-300:]}")
            return row
        got = [msgspec.json.decode(x.payload, type=Heartbeat).seq for x in Scan(str(fixed)).samples()
               if x.key == TELEMETRY_KEY]
        before = sum(1 for t in sent_ns if t < kill_ns)
        # what was recovered is a prefix (checked below), so the first one lost is the next one sent
        first_lost = len(got) if len(got) < before else None
        row.update(sent_before_kill=before, recovered=len(got), kill_lost=max(before - len(got), 0),
                   kill_loss_s=round((kill_ns - sent_ns[first_lost]) / 1e9, 3) if first_lost is not None else 0.0,
                   in_order=got == list(range(len(got))))
        if not row["in_order"]:
            row.update(failed=True, note="recovered messages are not the first ones sent, in order")
        return row
    except (subprocess.TimeoutExpired, RuntimeError) as exc:
        row.update(failed=True, note=f"{type(exc).__name__}: {exc}")
        return row
    finally:
        _stop_and_clean((rec, router), workdir, f"kill{seed}*.mcap")


KILL_HEADER = ["seed", "kill at s", "sent before kill", "recovered", "lost", "lost span s", "in order", "note"]


def kill_summary(rows: list[dict[str, Any]]) -> tuple[dict[str, Any], list[list[Any]]]:
    """The kill runs' summary and their table rows (under ``KILL_HEADER``)."""
    ok = [r for r in rows if not r["failed"]]
    summary = {"kill_runs": len(rows), "kill_failures": len(rows) - len(ok),
               "kill_lost_max": max((r["kill_lost"] for r in ok), default=None),
               "kill_loss_s_max": max((r["kill_loss_s"] for r in ok), default=None)}
    table = [[r["seed"], r["kill_after_s"], f"{r['sent_before_kill']:,d}", f"{r['recovered']:,d}",
              f"{r['kill_lost']:,d}", r["kill_loss_s"], "yes" if r["in_order"] else "no",
              r["note"] or ("FAILED" if r["failed"] else "")] for r in rows]
    table.append(["**all**", "", "", "", summary["kill_lost_max"], summary["kill_loss_s_max"], "",
                  f"failures: {summary['kill_failures']}"])
    return summary, table


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_publish":
        print(json.dumps(publish(argv[1], int(argv[2]), float(argv[3]), float(argv[4]))))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=_seeds, default=[0], help="inclusive seed range, e.g. 0-2 (default 0)")
    ap.add_argument("--out", required=True, help="the JSON results file")
    ap.add_argument("--minutes", type=float, default=10.0, help="recording minutes the burst is equivalent to")
    ap.add_argument("--speedup", type=float, default=0.0, help="times real time; 0 = as fast as BLOCK allows")
    ap.add_argument("--kill-after-s", type=float, default=0.0,
                    help="also kill -9 a recorder this many seconds into a real-time telemetry run (0: off)")
    args = ap.parse_args(argv)
    if args.minutes < 0 or args.kill_after_s < 0 or (args.minutes == 0 and args.kill_after_s == 0):
        ap.error("--minutes and --kill-after-s must be >= 0, and one of them > 0")
    rows = []
    kills: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        for seed in args.seeds:
            if args.minutes > 0:
                row = run_one(seed, args.minutes, args.speedup, Path(tmp))
                rows.append(row)
                print(f"seed {seed}: {json.dumps(row)}", file=sys.stderr, flush=True)
            if args.kill_after_s > 0:
                kills.append(run_kill(seed, args.kill_after_s, Path(tmp)))
                print(f"seed {seed} kill: {json.dumps(kills[-1])}", file=sys.stderr, flush=True)
    ok = [r for r in rows if "wall_s" in r]
    published = sum(r["published"] for r in rows)
    recorded = sum(r["recorded"] for r in rows)
    lost = sum(r["lost"] for r in rows)
    summary = {
        "runs": len(rows), "failures": sum(bool(r["failed"]) for r in rows),
        "minutes_equivalent": args.minutes, "speedup_requested": args.speedup,
        "published": published, "recorded": recorded, "lost": lost,
        "loss_rate": lost / published if published else None,
        "wall_s": round(sum(r["wall_s"] for r in ok) / len(ok), 2) if ok else None,
        "mb_per_s": round(sum(r["mb_per_s"] for r in ok) / len(ok), 1) if ok else None,
    }
    eq = (f"{args.minutes:g} min of 2 x 640x480x3 rgb8 frames at {FRAME_HZ} Hz + {TELEMETRY_HZ} Hz telemetry "
          f"= {len(schedule(args.minutes)):,d} messages, "
          + ("as fast as BLOCK allows" if args.speedup <= 0 else f"at {args.speedup:g}x real time"))
    header = ["seed", "published", "recorded", "lost", "loss rate", "wall s", "x real time", "MB/s", "file MB",
              "zstd ratio", "peak backlog", "note"]
    table = []
    for r in rows:
        rate = f"{r['lost'] / r['published']:.2%}" if r["published"] else "-"
        table.append([r["seed"], f"{r['published']:,d}", f"{r['recorded']:,d}", f"{r['lost']:,d}", rate,
                      r.get("wall_s", "-"), r.get("speedup_achieved", "-"), r.get("mb_per_s", "-"),
                      r.get("file_mb", "-"), r.get("compression", "-"), r.get("peak_backlog", "-"),
                      r["note"] or ("FAILED" if r["failed"] else "")])
    lr = summary["loss_rate"]
    table.append(["**all**", f"{published:,d}", f"{recorded:,d}", f"{lost:,d}",
                  f"{lr:.2%}" if lr is not None else "-", summary["wall_s"], "", summary["mb_per_s"], "", "", "",
                  f"failures: {summary['failures']}"])
    kill_table: list[list[Any]] = []
    kill_title = f"Recorder kill -9 after {args.kill_after_s:g} s of {TELEMETRY_HZ} Hz telemetry, then recover"
    if kills:
        kill_sum, kill_table = kill_summary(kills)
        summary.update(kill_sum)
    if rows:
        write_report(Path(args.out), summary=summary, header=header, rows=table,
                     title=f"Recorder loss: {eq}; every key BLOCK (lossy=False)", runs=rows, kills=kills)
        if kills:
            print(f"\n### {kill_title}\n\n{markdown_table(KILL_HEADER, kill_table)}")
    else:
        write_report(Path(args.out), summary=summary, header=KILL_HEADER, rows=kill_table, title=kill_title,
                     runs=rows, kills=kills)
    return 0


if __name__ == "__main__":
    sys.exit(main())
