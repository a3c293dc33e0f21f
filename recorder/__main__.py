"""``python -m recorder {record,info,cat,play,recover}``: record the bus to MCAP, inspect it, replay it.

    python -m recorder record --out run.mcap --duration 10   # the local system, as the recorder identity
    python -m recorder info run.mcap
    python -m recorder cat run.mcap --include 'lab/heartbeat/**' | head
    python -m recorder play run.mcap --prefix replay --rate 2
    python -m recorder recover cut.mcap fixed.mcap

The bus settings come from the environment (``services.runtime.config``; with no endpoint set, the
local system over TLS with ``./certs``); ``--endpoint`` and ``--root`` override them. Exit codes:
0 done, 1 a file problem (missing, not MCAP, truncated), 2 bad usage, 3 no router.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace

from recorder.cat import cat
from recorder.errors import EXIT_BUS, EXIT_FILE, EXIT_USAGE, RecorderError
from recorder.info import file_info, print_info
from recorder.keys import KeyFilter
from recorder.play import PlayOptions, play
from recorder.record import RecordOptions, record
from recorder.recover import recover
from services.runtime.config import BusConfig, ConfigError, local_system_env
from services.runtime.log import setup_logging
from services.runtime.usage import epilog

EXIT_CODES = (
    (0, "done"),
    (EXIT_FILE, "a file problem: missing, not MCAP, truncated, or --out exists without --force"),
    (EXIT_USAGE, "bad usage or bad configuration: a bad option, key expression, --remap or variable"),
    (EXIT_BUS, "no router (record, play)"),
)


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _count(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return v


def _filters(p: argparse.ArgumentParser) -> None:
    p.add_argument("--include", "-i", action="append", default=[], metavar="KEYEXPR",
                   help="keep keys matching this Zenoh key expression (repeatable)")
    p.add_argument("--exclude", "-x", action="append", default=[], metavar="KEYEXPR",
                   help="drop keys matching this key expression (repeatable)")


def _bus(p: argparse.ArgumentParser) -> None:
    p.add_argument("--endpoint", help="router endpoint (default: $AUTOCHEM_ZENOH_ENDPOINT)")
    p.add_argument("--root", help="key root (default: $AUTOCHEM_BUS_ROOT or lab)")


def parser(prog: str = "python -m recorder") -> argparse.ArgumentParser:
    """The recorder's command line; ``prog`` is the command that runs it (``autochem`` runs
    ``record`` and ``play`` as ``autochem record``, ``autochem play``)."""
    usage, raw = epilog(exit_codes=EXIT_CODES), argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(prog=prog, description="Record the bus to MCAP, inspect it, replay it.", epilog=usage,
                                 formatter_class=raw)
    sub = ap.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("record", help="record the bus to an MCAP file", epilog=usage, formatter_class=raw)
    r.add_argument("--out", "-o", required=True,
                   help="the MCAP file to write; strftime fields are expanded (run-%%Y%%m%%d-%%H%%M%%S.mcap)")
    r.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    _filters(r)
    r.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds")
    r.add_argument("--max-messages", type=_count, metavar="N", help="stop after N messages")
    r.add_argument("--flush-s", type=_positive, default=0.5, help="write the open chunk every S s (default 0.5)")
    r.add_argument("--chunk-kib", type=_count, default=256, help="chunk size in KiB (default 256)")
    r.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    r.add_argument("--backlog-mib", type=_count, default=1024,
                   help="past this much unwritten data, hold the publishers back instead of buffering (default 1024)")
    r.add_argument("--progress-s", type=float, default=1.0, metavar="S", help="progress period on stderr; 0: off")
    _bus(r)

    i = sub.add_parser("info", help="summarise a recording", epilog=usage, formatter_class=raw)
    i.add_argument("file")
    i.add_argument("--json", action="store_true", help="machine-readable output")

    c = sub.add_parser("cat", help="print a recording as NDJSON", epilog=usage, formatter_class=raw)
    c.add_argument("file")
    _filters(c)
    c.add_argument("--max", type=_count, metavar="N", help="print at most N messages")

    pl = sub.add_parser("play", help="republish a recording with its original timing", epilog=usage, formatter_class=raw)
    pl.add_argument("file")
    pl.add_argument("--rate", type=_positive, default=1.0, help="speed factor (default 1)")
    pl.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    pl.add_argument("--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    _filters(pl)
    to = pl.add_mutually_exclusive_group()
    to.add_argument("--prefix", metavar="P", help="publish under P/<recorded key>, e.g. --prefix replay")
    to.add_argument("--remap", action="append", default=[], metavar="FROM=TO",
                    help="replace the key prefix FROM by TO (repeatable; first match wins)")
    pl.add_argument("--allow-live", action="store_true", help="allow publishing onto the live root")
    pl.add_argument("--delay", type=float, default=0.0, metavar="S", help="wait S seconds before the first message")
    pl.add_argument("--progress-s", type=float, default=1.0, metavar="S", help="progress period on stderr; 0: off")
    _bus(pl)

    rc = sub.add_parser("recover", help="rebuild a valid MCAP from a truncated one", epilog=usage, formatter_class=raw)
    rc.add_argument("src", metavar="IN")
    rc.add_argument("dst", metavar="OUT")
    rc.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    return ap


def _config(args: argparse.Namespace) -> BusConfig:
    # by hand, with nothing set, it joins the local system (python -m services up) as the recorder
    env = dict(os.environ)
    if args.endpoint:
        env["AUTOCHEM_ZENOH_ENDPOINT"] = args.endpoint
    cfg = BusConfig.from_env("recorder", env if args.endpoint else local_system_env(env))
    if args.root:
        cfg = replace(cfg, root=args.root.strip("/"))
    BusConfig.__post_init__(cfg)
    return cfg


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def run(args: argparse.Namespace) -> int:
    err = sys.stderr
    if args.cmd == "record":
        cfg = _config(args)
        setup_logging("recorder", cfg.log_level)
        record(RecordOptions(out=time.strftime(args.out), force=args.force, include=args.include, exclude=args.exclude,
                             duration_s=args.duration, max_messages=args.max_messages, flush_s=args.flush_s,
                             chunk_kib=args.chunk_kib, compression=args.compression,
                             progress_s=args.progress_s, backlog_mib=args.backlog_mib), cfg, _stop_on_signals(), err)
        return 0
    if args.cmd == "info":
        info = file_info(args.file)
        print_info(info, sys.stdout, as_json=args.json)
        return 0 if info.complete else EXIT_FILE
    if args.cmd == "cat":
        scan = cat(args.file, KeyFilter(args.include, args.exclude), sys.stdout, args.max)
        sys.stdout.flush()
        if scan.truncated or not scan.complete:
            from recorder.mcapio import describe_truncation
            print(f"warning: {describe_truncation(args.file, scan)}", file=err)
            return EXIT_FILE
        return 0
    if args.cmd == "play":
        cfg = _config(args)
        setup_logging("recorder", cfg.log_level)
        play(PlayOptions(path=args.file, rate=args.rate, loop=args.loop, start_offset_s=args.start_offset,
                         include=args.include, exclude=args.exclude, prefix=args.prefix, remap=args.remap,
                         allow_live=args.allow_live, delay_s=args.delay, progress_s=args.progress_s),
             cfg, _stop_on_signals(), err)
        return 0
    if args.cmd == "recover":
        recover(args.src, args.dst, force=args.force, err=err)
        return 0
    raise AssertionError(args.cmd)  # argparse only lets the commands above through


def main(argv: Sequence[str] | None = None, prog: str = "python -m recorder") -> int:
    args = parser(prog).parse_args(argv)
    try:
        return run(args)
    except RecorderError as exc:
        print(f"recorder {args.cmd}: error: {exc.message}", file=sys.stderr)
        return exc.exit_code
    except ConfigError as exc:
        print(f"recorder {args.cmd}: bad configuration: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # `cat | head` closed the pipe: not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
