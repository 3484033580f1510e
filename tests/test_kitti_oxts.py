"""The IMU of real KITTI sequences from the raw drives (egofusion.data.kitti_oxts, its command).

Every test writes a small raw drive in KITTI raw's own formats (absolute timestamps with
nanoseconds, one OXTS file a sample, the synced camera's timestamps, calib_imu_to_velo.txt) and
an odometry sequence folder with times.txt, then builds and reads back its oxts/.
"""

from __future__ import annotations

import datetime as dt
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from egofusion.data.kitti import write_times
from egofusion.data.kitti_errors import KittiFormatError
from egofusion.data.kitti_imu import ImuGapWarning, pair_windows, read_imu
from egofusion.data.kitti_imu_cli import main, parse_sequence_spec
from egofusion.data.kitti_oxts import (
    ODOMETRY_TO_RAW,
    MissingImuWarning,
    OxtsClockWarning,
    OxtsTimestampWarning,
    RawDrive,
    build_imu,
    build_sequence_imu,
    increasing_mask,
    parse_raw_timestamp,
    read_oxts_data,
    read_raw_timestamps,
)

DRIVE = RawDrive("2011_09_30", "9999", 5, 34)  # 30 odometry frames from synced frame 5
SEQ = "07"
R = np.array([9.999976e-01, 7.553071e-04, -2.035826e-03, -7.854027e-04, 9.998898e-01,
              -1.482298e-02, 2.024406e-03, 1.482454e-02, 9.998881e-01])  # fmt: skip
T = np.array([-8.086759e-01, 3.195559e-01, -7.997231e-01])  # KITTI 2011_09_30's
NS = 1_000_000_000
START_NS = (12 * 3600 + 55 * 60 + 34) * NS + 864_338_432  # 12:55:34.864338432 of the day
AX, WZ = 11, 19  # columns of OXTS_FIELDS


def _stamp(day: dt.date, ns: int) -> str:
    """KITTI raw's timestamp line for ``ns`` nanoseconds after midnight of ``day``."""
    d, rest = divmod(int(ns), 86400 * NS)
    h, rest = divmod(rest, 3600 * NS)
    m, rest = divmod(rest, 60 * NS)
    s, frac = divmod(rest, NS)
    return f"{day + dt.timedelta(days=d)} {h:02d}:{m:02d}:{s:02d}.{frac:09d}"


def _camera_ns(n: int, seed: int = 0) -> np.ndarray:
    """Synced camera times, about 10.36 Hz with 1 ms jitter, as KITTI's."""
    rng = np.random.default_rng(seed)
    return START_NS + np.arange(n) * 103_600_000 + rng.integers(-1_000_000, 1_000_000, n)


def _imu_ns(cam_ns: np.ndarray, before: float = 0.3, after: float = 0.3, seed: int = 1):
    """IMU times at 100 Hz with 20 us jitter from ``before`` s ahead of the first camera time
    to ``after`` s past the last."""
    rng = np.random.default_rng(seed)
    n = int((cam_ns[-1] - cam_ns[0]) / 1e7 + (before + after) * 100)
    t = cam_ns[0] - int(before * NS) + np.arange(n) * 10_000_000
    return t + rng.integers(-20_000, 20_000, n)


def _fields(imu_ns: np.ndarray, origin_ns: int, seed: int = 2) -> np.ndarray:
    """``(N, 30)`` OXTS rows: random, but ax = 0.5 t + 1 and wz = 0.2 t on the odometry clock."""
    rng = np.random.default_rng(seed)
    f = rng.normal(size=(len(imu_ns), 30)) * 10.0
    t = (imu_ns - origin_ns) / 1e9
    f[:, AX] = 0.5 * t + 1.0
    f[:, WZ] = 0.2 * t
    return f


def write_raw_drive(raw: Path, drive: RawDrive, cam_ns, imu_ns, fields) -> Path:
    """The raw files of ``drive`` under ``raw``; returns the extract's oxts/ folder."""
    day = drive.day
    oxts = drive.extract_oxts(raw)
    (oxts / "data").mkdir(parents=True, exist_ok=True)
    (oxts / "timestamps.txt").write_text("".join(_stamp(day, t) + "\n" for t in imu_ns))
    for i, row in enumerate(fields):
        (oxts / "data" / f"{i:010d}.txt").write_text(" ".join(f"{v:.12g}" for v in row) + "\n")
    cam = drive.sync_camera_times(raw)
    cam.parent.mkdir(parents=True, exist_ok=True)
    cam.write_text("".join(_stamp(day, t) + "\n" for t in cam_ns))
    drive.calib(raw).write_text(
        "calib_time: 25-May-2012 16:47:16\n"
        f"R: {' '.join(f'{v:e}' for v in R)}\nT: {' '.join(f'{v:e}' for v in T)}\n"
    )
    return oxts


def write_times_txt(odo: Path, seq: str, cam_ns: np.ndarray, drive: RawDrive, scale=1.0):
    """``times.txt`` of the odometry sequence: the synced camera times from frame ``first``."""
    sel = cam_ns[drive.first : drive.last + 1]
    path = odo / "sequences" / seq / "times.txt"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_times(path, (sel - sel[0]) / 1e9 * scale)
    return path


@pytest.fixture
def drive_files(tmp_path):
    """A raw drive of 40 synced frames and its 30-frame odometry sequence; returns a dict."""
    raw, odo = tmp_path / "raw", tmp_path / "odometry"
    cam = _camera_ns(DRIVE.last + 6)
    imu = _imu_ns(cam)
    fields = _fields(imu, int(cam[DRIVE.first]))
    oxts = write_raw_drive(raw, DRIVE, cam, imu, fields)
    times_path = write_times_txt(odo, SEQ, cam, DRIVE)
    return dict(raw=raw, odo=odo, cam=cam, imu=imu, fields=fields, oxts=oxts, times=times_path)


def _build(f, **kw):
    return build_sequence_imu(f["raw"], f["odo"], SEQ, drive=DRIVE, **kw)


def _no_warnings(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn()


def test_happy_path_aligns_exactly_and_round_trips(drive_files):
    f = drive_files
    summary = _no_warnings(lambda: _build(f))
    rec = read_imu(f["odo"] / "sequences" / SEQ)
    times = np.loadtxt(f["times"])
    # Expected independently, in integer nanoseconds: frame 0 of the sequence is camera frame 5.
    t_all = (f["imu"] - f["cam"][DRIVE.first]) / 1e9 + times[0]
    lo = np.flatnonzero(t_all <= times[0])[-1]
    hi = np.flatnonzero(t_all >= times[-1])[0]
    np.testing.assert_allclose(rec.times, t_all[lo : hi + 1], rtol=0, atol=1e-6)
    assert rec.times[0] <= times[0] < rec.times[1] and rec.times[-2] < times[-1] <= rec.times[-1]
    np.testing.assert_allclose(rec.fields, f["fields"][lo : hi + 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec.T_velo_imu[:3, :3], R.reshape(3, 3))
    np.testing.assert_allclose(rec.T_velo_imu[:3, 3], T)
    assert "25-May-2012 16:47:16" in (rec.path / "calib_imu_to_velo.txt").read_text()

    windows, valid = pair_windows(rec, times)
    assert windows.shape == (len(times) - 1, 11, 6) and valid.all()
    counts = np.searchsorted(rec.times, times[1:], "right") - np.searchsorted(rec.times, times[:-1])
    assert counts.min() >= 10  # 100 Hz over 0.1036 s pairs
    # ax = 0.5 t + 1 on the odometry clock: the windows sample it at the frame times.
    query = times[:-1, None] + np.diff(times)[:, None] * np.linspace(0, 1, 11)[None]
    np.testing.assert_allclose(windows[..., 0], 0.5 * query + 1.0, atol=1e-5)
    np.testing.assert_allclose(windows[..., 5], 0.2 * query, atol=1e-5)

    assert summary.n_samples == hi - lo + 1 and summary.n_holes == 0 and summary.n_dropped == 0
    assert summary.n_short_pairs == 0 and summary.n_pairs == len(times) - 1
    assert 99 < summary.rate_hz < 101 and summary.clock_diff_s < 1e-5
    assert re.match(r"07  2011_09_30_drive_9999 frames 5-34: \d+ samples, 100\.0 Hz, 0 hole",
                    summary.line())  # fmt: skip


def test_rerun_overwrites_with_the_same_bytes(drive_files):
    f = drive_files
    out = _build(f).out_dir
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    (out / "data.txt").write_text("stale\n")
    _build(f)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first


def test_raw_timestamps_keep_nanoseconds_and_cross_midnight(tmp_path):
    day = dt.date(2011, 10, 3)
    assert parse_raw_timestamp("2011-10-03 12:55:34.864338432", day) == pytest.approx(
        46534.864338432, abs=1e-9
    )
    assert parse_raw_timestamp("2011-10-04 00:00:00.5", day) == 86400.5
    p = tmp_path / "timestamps.txt"
    p.write_text("2011-10-03 12:55:34.864338432\n2011-10-03 12:55:34.874338432\n\n")
    np.testing.assert_allclose(np.diff(read_raw_timestamps(p)), [0.01], atol=1e-9)
    p.write_text("2011-10-03 12:55:34.864338432\n12:55:34.874\n")
    with pytest.raises(KittiFormatError, match=r"timestamps\.txt:2: expected one time a line"):
        read_raw_timestamps(p)


@pytest.mark.parametrize(
    "remove, names",
    [
        ("extract", ["2011_09_30_drive_0016_extract", "sequence 04", "_extract.zip"]),
        ("sync", ["2011_09_30_drive_0016_sync/image_02/timestamps.txt", "_sync.zip"]),
        ("calib", ["2011_09_30/calib_imu_to_velo.txt", "2011_09_30_calib.zip"]),
    ],
)
def test_a_missing_drive_names_the_folder_and_the_sequence(tmp_path, remove, names):
    drive = ODOMETRY_TO_RAW["04"]
    raw, odo = tmp_path / "raw", tmp_path / "odo"
    cam = _camera_ns(drive.last + 3)
    imu = _imu_ns(cam)
    write_raw_drive(raw, drive, cam, imu, _fields(imu, int(cam[0])))
    write_times_txt(odo, "04", cam, drive)
    target = {"extract": drive.extract_oxts(raw), "sync": drive.sync_camera_times(raw),
              "calib": drive.calib(raw)}[remove]  # fmt: skip
    if target.is_dir():
        for p in sorted(target.rglob("*"), reverse=True):
            p.rmdir() if p.is_dir() else p.unlink()
        target.rmdir()
    else:
        target.unlink()
    with pytest.raises(KittiFormatError) as err:
        build_sequence_imu(raw, odo, "04")
    for name in names:
        assert name in str(err.value)
    assert "sequence 04" in str(err.value)


def test_a_malformed_line_names_file_and_line(drive_files):
    f = drive_files
    bad = f["oxts"] / "data" / "0000000100.txt"  # inside the sequence's frames
    bad.write_text(" ".join(["1.0"] * 29) + "\n")
    with pytest.raises(KittiFormatError, match=r"0000000100\.txt:1: expected 30 finite number.*"
                       r"got 29 field"):  # fmt: skip
        _build(f)
    bad.write_text(" ".join(["1.0"] * 29 + ["nan"]) + "\n")
    with pytest.raises(KittiFormatError, match=r"0000000100\.txt:1: expected 30 finite"):
        read_oxts_data(f["oxts"])


def test_a_missing_data_file_is_named(drive_files):
    f = drive_files
    (f["oxts"] / "data" / "0000000042.txt").unlink()
    with pytest.raises(KittiFormatError, match=r"first missing is 0000000042\.txt"):
        _build(f)


def test_a_timestamp_hole_warns_and_flags_the_pairs_inside(drive_files):
    f = drive_files
    t_odo = (f["imu"] - f["cam"][DRIVE.first]) / 1e9
    keep = ~((t_odo > 1.0) & (t_odo < 1.4))
    write_raw_drive(f["raw"], DRIVE, f["cam"], f["imu"][keep], f["fields"][keep])
    for p in (f["oxts"] / "data").glob("*.txt"):  # the fewer samples: drop the extra files
        if int(p.stem) >= keep.sum():
            p.unlink()
    with pytest.warns(ImuGapWarning, match=r"sequences/07/oxts/timestamps\.txt: \d+ frame pair"):
        with pytest.warns(OxtsTimestampWarning) as rec:
            summary = _build(f)
    msg = str(rec[0].message)
    assert str(f["oxts"] / "timestamps.txt") in msg and "1 timestamp hole(s)" in msg
    gap = float(re.search(r"largest ([\d.]+) s", msg).group(1))
    assert 0.40 <= gap <= 0.42
    assert summary.n_holes == 1 and summary.max_gap_s == pytest.approx(gap, abs=1e-3)
    # Frames 0.1036 s apart: the pairs fully inside (1.0, 1.4) s are 10-12, about 3 of them.
    times = np.loadtxt(f["times"])
    _, valid = pair_windows(read_imu(f["odo"] / "sequences" / SEQ), times, warn=False)
    short = np.flatnonzero(~valid)
    assert summary.n_short_pairs == short.size >= 2
    assert np.all((times[short] > 0.9) & (times[short + 1] < 1.5))


def test_too_few_samples_where_the_recording_ends_early(tmp_path):
    raw, odo = tmp_path / "raw", tmp_path / "odometry"
    cam = _camera_ns(DRIVE.last + 6)
    end = cam[DRIVE.last] - 250_000_000  # the IMU stops 0.25 s before the last frame
    imu = _imu_ns(cam)
    imu = imu[imu < end]
    write_raw_drive(raw, DRIVE, cam, imu, _fields(imu, int(cam[DRIVE.first])))
    write_times_txt(odo, SEQ, cam, DRIVE)
    with pytest.warns(ImuGapWarning, match="fewer than 3 IMU samples"):
        with pytest.warns(OxtsTimestampWarning, match=r"ends 0\.2\d+ s before the last frame"):
            summary = build_sequence_imu(raw, odo, SEQ, drive=DRIVE)
    assert summary.n_short_pairs >= 2 and summary.n_holes == 0
    # And a sequence whose pairs all need more than 100 Hz gives them: every pair is short.
    with pytest.warns(ImuGapWarning):
        with pytest.warns(OxtsTimestampWarning):
            strict = build_sequence_imu(raw, odo, SEQ, drive=DRIVE, min_samples=20)
    assert strict.n_short_pairs == strict.n_pairs == 29


def test_duplicate_and_backward_times_are_dropped(drive_files):
    f = drive_files
    imu, fields = f["imu"].copy(), f["fields"].copy()
    imu[150] = imu[149]  # a duplicate line
    imu[200] = imu[198] - 1000  # a step back
    imu[10] = imu[9]  # before frame 0: outside the sequence, not counted
    write_raw_drive(f["raw"], DRIVE, f["cam"], imu, fields)
    stamps = f["oxts"] / "timestamps.txt"
    lines = stamps.read_text().splitlines(keepends=True)
    lines[300] = "\n"  # a lost sample, as in some KITTI raw files; its data file stays
    stamps.write_text("".join(lines))
    cam = DRIVE.sync_camera_times(f["raw"])
    lines = cam.read_text().splitlines(keepends=True)
    lines[DRIVE.first + 10] = "\n"  # a blank camera line inside the sequence is left out
    cam.write_text("".join(lines))
    pattern = r"dropped 3 sample\(s\) within frames 5-34: 1 blank line\(s\) and 2 whose time"
    with pytest.warns(OxtsTimestampWarning, match=pattern + r".*first at line 151"):
        summary = _build(f)
    rec = read_imu(f["odo"] / "sequences" / SEQ)
    assert np.all(np.diff(rec.times) > 0) and summary.n_dropped == 3
    assert not np.isin(np.round(rec.fields[:, 0], 6), np.round(fields[[150, 200, 300], 0], 6)).any()
    lines[DRIVE.first] = "\n"  # but frame 0's time is needed
    cam.write_text("".join(lines))
    with pytest.raises(KittiFormatError, match=rf"timestamps\.txt:{DRIVE.first + 1}: blank line"):
        _build(f)
    assert increasing_mask(np.array([0.0, 1.0, 1.0, 0.5, 2.0])).tolist() == [
        True, True, False, False, True]  # fmt: skip
    assert increasing_mask(np.array([np.nan, 1.0, np.nan, 2.0])).tolist() == [
        False, True, False, True]  # fmt: skip


def test_times_txt_disagreement_warns_naming_both_files(drive_files):
    f = drive_files
    write_times_txt(f["odo"], SEQ, f["cam"], DRIVE, scale=1.01)  # 1 % slow: 30 ms at 3 s
    with pytest.warns(OxtsClockWarning) as rec:
        summary = _build(f)
    msg = str(rec[0].message)
    assert str(DRIVE.sync_camera_times(f["raw"])) in msg and str(f["times"]) in msg
    ms = float(re.search(r"disagree by up to ([\d.]+) ms", msg).group(1))
    assert 29.0 < ms < 31.0 and summary.clock_diff_s == pytest.approx(ms / 1e3, abs=1e-4)


def test_a_frame_count_mismatch_is_an_error(drive_files):
    f = drive_files
    write_times(f["times"], np.arange(12) * 0.1)
    with pytest.raises(KittiFormatError, match=r"times\.txt: 12 frame\(s\), but sequence 07 is "
                       r"synced frames 5-34"):  # fmt: skip
        _build(f)


def test_sequence_03_is_skipped_with_a_warning(tmp_path):
    with pytest.warns(
        MissingImuWarning, match=r"sequence 03 has no raw IMU.*2011_09_26_drive_0067"
    ):
        assert build_imu(tmp_path / "raw", tmp_path / "odo", ["03"]) == []
    with pytest.raises(ValueError, match="sequence 11: no raw drive"):
        build_imu(tmp_path / "raw", tmp_path / "odo", ["11"])
    with pytest.raises(ValueError, match="sequence 03: no raw IMU"):
        build_sequence_imu(tmp_path / "raw", tmp_path / "odo", "03")


def test_the_mapping_table_is_the_devkits():
    frames = {s: d.n_frames for s, d in ODOMETRY_TO_RAW.items()}
    # Frame counts of sequences 00-10 (KITTI's poses files, docs/REAL_KITTI.md).
    assert frames == {"00": 4541, "01": 1101, "02": 4661, "03": 801, "04": 271, "05": 2761,
                      "06": 1101, "07": 1101, "08": 4071, "09": 1591, "10": 1201}  # fmt: skip
    assert ODOMETRY_TO_RAW["08"] == RawDrive("2011_09_30", "0028", 1100, 5170)
    assert parse_sequence_spec("00-02,4") == ["00", "01", "02", "04"]


def test_command_end_to_end(tmp_path, capsys):
    drive = ODOMETRY_TO_RAW["04"]  # the real table: 271 frames, 2.8k OXTS files
    raw, odo = tmp_path / "raw", tmp_path / "odometry"
    cam = _camera_ns(drive.last + 10)
    imu = _imu_ns(cam)
    write_raw_drive(raw, drive, cam, imu, _fields(imu, int(cam[drive.first])))
    write_times_txt(odo, "04", cam, drive)
    args = ["--raw", str(raw), "--odometry", str(odo), "--sequences", "03-04"]
    with pytest.warns(MissingImuWarning, match="sequence 03"):
        assert main(args) == 0
    out = capsys.readouterr().out
    assert re.search(r"^04  2011_09_30_drive_0016 frames 0-270: \d+ samples, 100\.0 Hz, "
                     r"0 hole\(s\), 0 dropped, 0/270 pairs short", out, re.M)  # fmt: skip
    assert "built 1 of 1 sequence(s)" in out
    rec = read_imu(odo / "sequences" / "04")
    first = (rec.path / "data.txt").read_bytes()
    assert rec.times[0] <= 0.0 and len(rec.times) > 2700
    with pytest.warns(MissingImuWarning):
        assert main(args) == 0  # idempotent
    assert (rec.path / "data.txt").read_bytes() == first

    # A sequence whose drive is not downloaded fails alone, and the status says so.
    write_times_txt(odo, "05", _camera_ns(2761), ODOMETRY_TO_RAW["05"])
    assert main(["--raw", str(raw), "--odometry", str(odo), "--sequences", "04,05"]) == 2
    out = capsys.readouterr().out
    assert "05  FAILED:" in out and "2011_09_30_drive_0018_extract" in out
    assert "built 1 of 2 sequence(s)" in out and "failed: 05" in out
    assert main(["--raw", str(raw), "--odometry", str(odo), "--sequences", "06"]) == 2
    assert "06  FAILED:" in capsys.readouterr().out  # no sequences/06 folder
    with pytest.raises(SystemExit) as err:
        main(["--raw", str(raw), "--odometry", str(odo), "--sequences", "x"])
    assert err.value.code == 2
