"""Shared plumbing of the study scripts: arguments, output folder, tables."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence


def parser(name: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"pendjax study run {name}", description=description)
    p.add_argument("--out", type=Path, default=Path("results") / name, help="output folder (default: results/%(prog)s)")
    p.add_argument("--quick", action="store_true", help="a small version that runs in seconds (tests, CI)")
    return p


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    """A GitHub-flavoured markdown table."""
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
