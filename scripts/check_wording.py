"""Fail when a tracked file speaks of how the work was organised instead of what the project is.

    python scripts/check_wording.py            # the files git tracks, and the untracked ones it does not ignore
    python scripts/check_wording.py FILE ...   # only these files

The project describes itself as it is now: history lives in git and in CHANGELOG.md. A line that
names a development session by its number, or speaks of the sessions as a whole, is reported with
its file and line number, and the exit code is 1. The zenoh ``Session`` API does not match. Exit codes: 0 clean,
1 a mention found, 2 git could not list the files.
"""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

# assembled from parts so that this file does not match its own pattern
_WORD = "sess" + "ion"
PATTERN = re.compile(rf"{_WORD}s? [0-9]|these {_WORD}s|in {_WORD}", re.IGNORECASE)


def mentions(path: pathlib.Path) -> list[tuple[int, str]]:
    """(line number, line) of every match in ``path``; a binary or unreadable file has none."""
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return []
    return [(i, line.strip()) for i, line in enumerate(text.splitlines(), 1) if PATTERN.search(line)]


def listed_files(root: pathlib.Path) -> list[pathlib.Path]:
    """The files git tracks under ``root``, and the untracked ones it does not ignore."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=root,
                         capture_output=True, check=True).stdout
    return [root / p for p in out.decode().split("\0") if p]


def main(argv: list[str]) -> int:
    root = pathlib.Path(__file__).resolve().parent.parent
    if argv:
        files = [pathlib.Path(a) for a in argv]
    else:
        try:
            files = listed_files(root)
        except (OSError, subprocess.CalledProcessError) as exc:
            print(f"check_wording: git could not list the files: {exc}", file=sys.stderr)
            return 2
    found = 0
    for f in files:
        if f.is_file():
            for n, line in mentions(f):
                shown = f.resolve().relative_to(root) if f.resolve().is_relative_to(root) else f
                print(f"{shown}:{n}: {line[:160]}")
                found += 1
    if found:
        print(f"check_wording: {found} line(s) speak of development sessions; say what the project is now "
              "(history belongs in git and CHANGELOG.md)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
