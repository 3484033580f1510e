"""The bench result as JSON (written atomically) and as a table with each figure's target."""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from egofusion.atomic import atomic_write_text
from egofusion.bench.targets import RANGED, TARGETS

__all__ = ["write_json", "publish", "render_table"]


def write_json(path: str | os.PathLike, result: Mapping[str, Any]) -> Path:
    """Write ``result`` as indented JSON, atomically (temp sibling, then rename)."""
    return atomic_write_text(path, json.dumps(result, indent=2, default=_json_default) + "\n")


def publish(
    result: dict[str, Any],
    name: str,
    folder: str | os.PathLike,
    out: str | os.PathLike | None = None,
    started: float | None = None,
) -> Path:
    """Finish a benchmark script's ``result`` and write it.

    Adds the machine at the end to the host block (``result["host"]``, from
    ``suite.host_info`` at the start; ``suite.finish_host_info``) and the provenance block
    (commit, command, machine, ``started`` to now), prints the load and GEMM speed at the start
    and the end, then writes ``<folder>/<name>_<cpu>_<date>.json`` (or ``out``) atomically and
    prints its path."""
    from egofusion.bench.suite import finish_host_info
    from egofusion.hardware import cpu_slug
    from egofusion.provenance import provenance

    host = finish_host_info(result["host"])
    result["provenance"] = provenance(started=started)
    print(
        "1-minute load average at the start / end: "
        f"{host.get('loadavg_1min')} / {host.get('loadavg_1min_end')}; float32 GEMM "
        f"{host.get('gemm_fp32_gflops', float('nan')):.0f} / {host['gemm_fp32_gflops_end']:.0f} "
        "GFLOP/s"
    )
    day = result["provenance"]["end"][:10]
    path = write_json(out or Path(folder) / f"{name}_{cpu_slug(host)}_{day}.json", result)
    print(f"wrote {path}")
    return path


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (tuple, set, frozenset)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _fmt(value: Any, unit: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if unit == "B":
        return f"{value / 1024:,.1f} KiB"
    if unit in ("GFLOP/s", "GOP/s"):
        return f"{value:,.1f} {unit}"
    if unit == "ms":
        return f"{value:,.1f} ms"
    if unit == "GiB":
        return f"{value:.2f} GiB"
    if unit == "/s":
        return f"{value:,.2f}/s"
    return f"{value:.3f}{unit}"


def _range(result: Mapping[str, Any], key: str, unit: str) -> str:
    lo, hi = result.get(f"{key}_min"), result.get(f"{key}_max")
    if key not in RANGED or lo is None or hi is None:
        return ""
    return f"{_fmt(lo, unit)} .. {_fmt(hi, unit)}"


def render_table(result: Mapping[str, Any], file=None):
    """A rich table of every figure with its range, target and pass/fail; returns the Table."""
    from rich.console import Console
    from rich.table import Table

    s = result["settings"]
    table = Table(
        title=f"egofusion-bench (preset {s['preset']}, encoder {s['encoder']}, "
        f"{result['host']['torch_threads']} torch threads, {result.get('total_seconds', '?')} s)"
    )
    cols = (("figure", "left"), ("median", "right"), ("range", "right"), ("target", "right"))
    for col, just in cols + (("", "center"),):
        table.add_column(col, justify=just)
    table.add_column("what", style="dim")
    for key, (op, target, unit, what) in TARGETS.items():
        if key not in result:
            continue  # an optional part that is missing; the note says why
        value = result.get(key)
        ok = result.get("passed", {}).get(key)
        verdict = "-" if ok is None else ("[green]pass[/]" if ok else "[red]FAIL[/]")
        tgt = "-" if op is None else f"{op} {_fmt(target, unit)}"
        emulated = [p for p, e in (result.get("emulated") or {}).items() if e and p in key]
        if emulated:
            what = f"{what} [{emulated[0]} emulated on this CPU: a brief probe]"
        table.add_row(key, _fmt(value, unit), _range(result, key, unit), tgt, verdict, what)
    for name in ("full", "cpu_preset"):
        split = result.get(f"latency_split_ms_{name}", {})
        if split:
            parts = ", ".join(f"{k} {v:.1f}" for k, v in split.items())
            table.add_row(f"  latency split {name}", "", "", "", "", parts + " (ms)")
    for key, note in result.get("notes", {}).items():
        table.add_row(f"  note: {key}", "", "", "", "", note)
    console = Console(file=file or sys.stdout)
    if not console.is_terminal:  # files and pipes: wide enough for one line per figure
        console = Console(file=file or sys.stdout, width=170)
    console.print(table)
    return table
