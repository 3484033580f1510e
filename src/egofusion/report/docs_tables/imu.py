"""docs/DATA.md's dead-reckoning block: the synthetic IMU's drift, from
``docs/results/imu_drift/drift.json`` (``python benchmarks/imu_drift.py``)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from egofusion.report.docs_tables.formatting import _md_table, _num
from egofusion.report.docs_tables.results import RESULTS, _BenchFile, _read_json

IMU_DRIFT = RESULTS / "imu_drift" / "drift.json"
_FRAME_DT = 0.1  # s: a window is reported where the sequence reaches it to within one frame
_PRESET_LABEL = {"default": "default", "full": "full-length", "tiny": "tiny"}
_TERM_LABEL = {"walk": "bias walk"}


def _sig(value: float, digits: int = 2) -> str:
    """``digits`` significant digits, no exponent (0.00080, 0.35, 7.1, 91)."""
    if value == 0 or not math.isfinite(value):
        return _num(value)
    places = max(0, digits - 1 - int(math.floor(math.log10(abs(value)))))
    return f"{value:.{places}f}"


def _length(metres: float) -> str:
    """0.9 mm, 2.2 cm, 1.65 m: the unit that keeps two or three digits."""
    if metres < 0.01:
        return f"{metres * 1e3:.1f} mm"
    if metres < 1.0:
        return f"{metres * 1e2:.1f} cm"
    return f"{_num(metres)} m"


def _label(entry: Mapping[str, Any]) -> str:
    return f"{_PRESET_LABEL.get(entry['preset'], entry['preset'])} {entry['sequence']}"


def _window_s(name: str) -> float | None:
    return float(name.removesuffix("s")) if name != "all" else None


def _reaches(row: Mapping[str, Any], name: str) -> bool:
    """Whether the sequence lasts the window (to within a frame: 59.9 s counts as 60 s)."""
    t = _window_s(name)
    return t is None or row["span_s"] >= t - _FRAME_DT - 1e-6


def _at(row: Mapping[str, Any], name: str) -> str:
    """A perfect-IMU cell: the worst position error up to the window, "-" where the sequence
    ends a frame or more before it, the window's last frame where that is not its end."""
    if not _reaches(row, name):
        return "-"
    w, t = row[name], _window_s(name)
    text = _length(w["position_m"])
    return text if t is None or w["until_s"] >= t else f"{text} ({_num(w['until_s'])} s)"


def _span(values: Iterable[float]) -> str:
    values = sorted(values)
    return f"{_sig(values[0])}-{_sig(values[-1])}"


def _names(labels: Sequence[str]) -> str:
    return labels[0] if len(labels) == 1 else ", ".join(labels[:-1]) + " and " + labels[-1]


def imu_drift(root: Path, page: Path) -> str:
    """DATA.md's dead-reckoning table (perfect IMU), the noisy drift and the term-by-term ratios."""
    if not (root / IMU_DRIFT).is_file():
        return (
            f"*`{IMU_DRIFT.as_posix()}` is not published yet (`python benchmarks/imu_drift.py`).*"
        )
    f = _BenchFile(IMU_DRIFT, _read_json(root, IMU_DRIFT))
    d = f.data
    rows, noisy = [], []  # noisy: (sequence entry, row)
    for entry in d["sequences"]:
        for r in entry["imu"]:
            if r["seed"] is not None:
                noisy.append((entry, r))
                continue
            rows.append(
                [
                    _label(entry),
                    f"{_num(r['span_s'])} s, {_num(r['length_m'])} m",
                    _at(r, "10s"),
                    _at(r, "60s"),
                    _at(r, "all"),
                    f"{_sig(r['all']['attitude_deg'])} deg",
                ]
            )
    header = ["sequence", "span", "position after 10 s", "after 60 s", "whole span", "attitude"]
    lines = ["Perfect IMU (`--sensor-noise none`), worst error up to that time:", ""]
    lines += _md_table(header, rows, "llrrrr")

    def over(name: str) -> tuple[list[dict], str]:
        picked = [(e, r) for e, r in noisy if _reaches(r, name)]
        return [r for _, r in picked], _names(list(dict.fromkeys(_label(e) for e, _ in picked)))

    r10, where10 = over("10s")
    r60, where60 = over("60s")
    longest = max(d["sequences"], key=lambda e: e["imu"][0]["span_s"])
    whole = [r for e, r in noisy if e is longest]
    seeds = ", ".join(str(s) for s in d["seeds"])
    lines += [
        "",
        f"KITTI-level noise (`--sensor-noise kitti`), seeds {seeds}: position drifts "
        f"{_span(r['10s']['position_m'] for r in r10)} m in 10 s ({where10}) and "
        f"{_span(r['60s']['position_m'] for r in r60)} m in 60 s ({where60}); heading "
        f"{_span(r['10s']['heading_deg'] for r in r10)} deg in 10 s, "
        f"{_span(r['60s']['heading_deg'] for r in r60)} deg in 60 s and "
        f"{_span(r['all']['heading_deg'] for r in whole)} deg over {_label(longest)} "
        f"({_num(whole[0]['span_s'])} s).",
    ]
    g, a = d["gyro_heading_drift"], d["accel_position_drift"]
    terms = ", ".join(f"{_TERM_LABEL.get(k, k)} {v['ratio']:.2f}" for k, v in g["terms"].items())
    lines += [
        "",
        f"Measured over predicted drift after {g['span_s']:g} s on "
        f"{_label(g)}, RMS over {g['seeds']} seeds: heading, each gyro term alone and all together, {terms}; "
        f"position, the accelerometer's white noise alone, {a['ratio']:.2f}.",
        "",
        f"*From {f.source(page)}: `{f.provenance.get('command', '')}`, "
        f"{_num(f.provenance.get('wall_s', math.nan))} s on {f.cpu}.*",
    ]
    return "\n".join(lines)
