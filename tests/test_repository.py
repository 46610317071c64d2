"""The repository itself: no file committed with a merge's conflict markers left in it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"^(<{7} |={7}$|>{7} )", re.M)


def test_no_tracked_text_file_holds_conflict_markers():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    hit = []
    for name in files:
        path = ROOT / name
        if path.suffix not in {".py", ".md", ".js", ".html", ".css", ".toml", ".json", ".cfg", ".txt", ".yaml"}:
            continue
        if path.is_file() and MARKER.search(path.read_text(errors="replace")):
            hit.append(name)
    assert hit == []
