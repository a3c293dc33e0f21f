"""Print the key table, or export JSON Schemas.

    python -m schemas                 # the table: key, kind, request type, reply type
    python -m schemas export out/schemas
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from schemas.jsonschema import root_object_schema
from schemas.table import ROUTES, message_types


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m schemas", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd")
    ex = sub.add_parser("export", help="write <Name>@<v>.json for every message type")
    ex.add_argument("dir", type=pathlib.Path)
    args = ap.parse_args(argv)
    if args.cmd == "export":
        args.dir.mkdir(parents=True, exist_ok=True)
        for tp in message_types():
            path = args.dir / f"{tp.schema_name()}.json"
            path.write_text(json.dumps(root_object_schema(tp), indent=2, sort_keys=True) + "\n")
        print(f"wrote {len(message_types())} schemas to {args.dir}")
        return 0
    w = max(len(r.rel) for r in ROUTES) + 5
    print(f"{'key (under lab/)':<{w}} {'kind':<6} {'message':<28} reply")
    for r in ROUTES:
        reply = r.reply.schema_name() if r.reply else ""
        print(f"{r.rel:<{w}} {r.kind:<6} {r.type.schema_name():<28} {reply}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
