"""Faults and bad input tried on ``regolith``, and what each gave (docs/reliability.md).

    python3 tools/reliability_trials.py --work /tmp/trials [--kills 24] [--seed 14] [--only files,cli,kills]

Three sets, each run as a new user would, through ``python3 -m regolith_sim.cli``:

* ``files`` (:data:`FILE_TRIALS`): malformed input files, each given to ``regolith run``
  with ``--out`` pointing at the folder of a complete earlier run. Wanted: exit 2, one
  line on stderr naming the file and the field, no traceback, and the folder of the
  earlier run byte for byte as it was (nothing lost or mixed).
* ``cli`` (:data:`CLI_TRIALS`): bad values of every option of every command. Wanted:
  exit 2 (render without a picture backend: 4), one line, no traceback, no folder made.
* ``kills``: runs of a rigid-ground case and of a coarse MPM case stopped by SIGINT,
  SIGTERM or SIGKILL at random times (NumPy generator, fixed seed: uniform from the moment
  the run takes its folder — its ``run.json`` appears — to 1.2 times the moment an
  uninterrupted run wrote its ``summary.json``, so that most fall while it sets up and
  steps and some while it draws its plots, writes its frames and exits; the interpreter's
  start before that, a few seconds of imports, is tried by two kills at fixed times),
  each followed by
  ``--resume`` (and ``--overwrite`` where the resume refuses: no checkpoint yet). Wanted:
  130/143 with one line saying how to resume (SIGKILL: -9, nothing printed) — or 0 where
  the signal came after the last step (the run says so) or after the run was complete —, no
  temporary file left after the resume, and the final ``timeseries.csv``, ``summary.json``
  (without wall times) and VTK frames equal, byte for byte, to an uninterrupted run's.

Writes ``trials.json`` (every trial and its outcome) and ``trials.md`` (the tables of
docs/reliability.md) into ``--work``. Exit status 1 when any trial did not give what
was wanted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RIGID_SRC = ROOT / "cases" / "examples" / "cel_rigid_flat.toml"
PY = sys.executable

# ----------------------------------------------------------------------------- fixtures


def rigid_case_text(name: str = "trial_rigid", duration: float = 0.2, rate: float = 1000.0) -> str:
    text = RIGID_SRC.read_text(encoding="utf-8").replace('name = "cel_rigid_flat"', f'name = "{name}"')
    return text.replace("duration = 2.0", f"duration = {duration}").replace("timeseries_rate = 1000.0",
                                                                            f"timeseries_rate = {rate}")


def mpm_case_text(name: str = "trial_mpm", duration: float = 0.3, frame_rate: float = 40.0) -> str:
    return (f'kind = "case"\nname = "{name}"\nlander = "cel_study"\nduration = {duration}\n'
            f'[touchdown]\nvertical_speed = 2.0\ngap = 0.01\n'
            f'[terrain]\nkind = "mpm"\nterrain = "box.toml"\nsoil = "soil3"\nresolution = "coarse"\n'
            f'[output]\ntimeseries_rate = 500.0\nframe_rate = {frame_rate}\n')


def make_fixtures(work: Path) -> dict[str, Path]:
    """Input files and folders the trials refer to (``{name}`` placeholders)."""
    fx = work / "fixtures"
    if fx.exists():
        shutil.rmtree(fx)
    fx.mkdir(parents=True)
    box = (ROOT / "terrains" / "lander_box.toml").read_text().replace("enabled = true", "enabled = false")
    (fx / "box.toml").write_text(box)
    (fx / "rigid.toml").write_text(rigid_case_text(duration=0.05))
    (fx / "mpm.toml").write_text(mpm_case_text())
    (fx / "soil.toml").write_text('kind = "soil"\n[soil]\npreset = "soil1"\n')
    (fx / "afile.txt").write_text("not a folder\n")
    (fx / "empty").mkdir()
    p = {k: fx / v for k, v in (("rigid", "rigid.toml"), ("mpm", "mpm.toml"), ("soil", "soil.toml"),
                                 ("file", "afile.txt"), ("empty", "empty"))}
    p["fx"] = fx
    p["nofile"] = fx / "no_such.toml"
    # a complete rigid run whose folder must stay untouched by every refused run, and a short
    # MPM run with frames (for the options of regolith render)
    p["done"] = fx / "done"
    _cli(["run", str(p["rigid"]), "--out", str(p["done"]), "--no-progress", "-q"], check=True)
    p["frames"] = fx / "frames"
    _cli(["run", str(p["mpm"]), "--out", str(p["frames"]), "--no-progress", "-q", "--duration", "0.03"], check=True)
    return p


# ----------------------------------------------------------------------------- malformed files

_R = rigid_case_text(duration=0.05)

#: (label, file name, content): malformed input files
FILE_TRIALS: list[tuple[str, str, bytes]] = [
    ("empty file", "empty.toml", b""),
    ("binary garbage", "binary.toml", bytes(range(256))),
    ("Latin-1 text (not UTF-8)", "latin1.toml", 'kind = "case"\nname = "caf\xe9"\n'.encode("latin-1")),
    ("UTF-8 with a byte-order mark, otherwise valid", "bom.toml", b"\xef\xbb\xbf" + _R.encode()),
    ("TOML syntax error (unclosed table)", "syntax.toml", b'kind = "case"\n[touchdown\n'),
    ("TOML syntax error (unterminated string)", "string.toml", b'kind = "case\nname = "x"\n'),
    ("duplicate key", "dup.toml", _R.replace('kind = "case"', 'kind = "case"\nkind = "case"').encode()),
    ("no kind", "nokind.toml", _R.replace('kind = "case"\n', "", 1).encode()),
    ("unknown kind 'cas'", "cas.toml", _R.replace('kind = "case"', 'kind = "cas"', 1).encode()),
    ("kind is a number", "kind_num.toml", _R.replace('kind = "case"', "kind = 3", 1).encode()),
    ("a soil file given as a case", "soilcase.toml", b'kind = "soil"\n[soil]\npreset = "soil1"\n'),
    ("misspelt key", "typo.toml", _R.replace("duration =", "duraton =").encode()),
    ("unknown table", "table.toml", (_R + "\n[outputs]\nframe_rate = 1.0\n").encode()),
    ("missing [touchdown]", "no_td.toml", _R.split("[touchdown]")[0].encode() + b'[terrain]\nkind = "rigid"\n'),
    ("missing vertical_speed", "no_vv.toml", _R.replace("vertical_speed = 2.0\n", "").encode()),
    ("vertical_speed as a word", "vv_str.toml", _R.replace("vertical_speed = 2.0", 'vertical_speed = "fast"').encode()),
    ("vertical_speed as a table", "vv_tab.toml", _R.replace("vertical_speed = 2.0",
                                                           "vertical_speed = { value = 2.0 }").encode()),
    ("name of 200 characters", "name.toml", _R.replace('name = "trial_rigid"', f'name = "{"n" * 200}"').encode()),
    ("vertical_speed = nan", "vv_nan.toml", _R.replace("vertical_speed = 2.0", "vertical_speed = nan").encode()),
    ("vertical_speed = inf", "vv_inf.toml", _R.replace("vertical_speed = 2.0", "vertical_speed = inf").encode()),
    ("vertical_speed = -1", "vv_neg.toml", _R.replace("vertical_speed = 2.0", "vertical_speed = -1.0").encode()),
    ("vertical_speed = 1e9", "vv_big.toml", _R.replace("vertical_speed = 2.0", "vertical_speed = 1e9").encode()),
    ("duration = 0", "dur0.toml", _R.replace("duration = 0.05", "duration = 0.0").encode()),
    ("duration = -5", "durneg.toml", _R.replace("duration = 0.05", "duration = -5.0").encode()),
    ("duration = nan", "durnan.toml", _R.replace("duration = 0.05", "duration = nan").encode()),
    ("gravity = 0", "g0.toml", _R.replace("gravity = 1.62", "gravity = 0.0").encode()),
    ("attitude_deg with 2 values", "att2.toml", _R.replace("attitude_deg = [0.0, 0.0, 0.0]",
                                                           "attitude_deg = [0.0, 0.0]").encode()),
    ("attitude_deg with 4 values", "att4.toml", _R.replace("attitude_deg = [0.0, 0.0, 0.0]",
                                                           "attitude_deg = [0.0, 0.0, 0.0, 0.0]").encode()),
    ("attitude_deg as a string", "att_s.toml", _R.replace("attitude_deg = [0.0, 0.0, 0.0]",
                                                          'attitude_deg = "level"').encode()),
    ("attitude angle 400 deg", "att400.toml", _R.replace("attitude_deg = [0.0, 0.0, 0.0]",
                                                         "attitude_deg = [400.0, 0.0, 0.0]").encode()),
    ("slope_deg = 90", "slope90.toml", _R.replace("slope_deg = 0.0", "slope_deg = 90.0").encode()),
    ("unknown normal law", "law.toml", _R.replace('law = "hunt_crossley"', 'law = "hooke"').encode()),
    ("friction without mu", "mu.toml", _R.replace('friction = { law = "coulomb", mu = 0.5 }',
                                                  'friction = { law = "coulomb" }').encode()),
    ("negative stiffness", "k.toml", _R.replace("stiffness = 4.74e9", "stiffness = -1.0").encode()),
    ("ground_offsets of 3 values for 4 legs", "offs.toml", _R.replace(
        'kind = "rigid"', 'kind = "rigid"\nground_offsets = [0.0, 0.0, 0.0]').encode()),
    ("unknown lander", "lander.toml", _R.replace('lander = "cel_study"', 'lander = "no_such_lander"').encode()),
    ("lander path to a folder", "lander_dir.toml", _R.replace('lander = "cel_study"', 'lander = "."').encode()),
    ("timeseries_rate = 0", "rate0.toml", _R.replace("timeseries_rate = 1000.0", "timeseries_rate = 0.0").encode()),
    ("terrain kind 'soft'", "tkind.toml", _R.replace('kind = "rigid"', 'kind = "soft"').encode()),
    ("MPM: unknown terrain", "mpm_terrain.toml", mpm_case_text().replace('terrain = "box.toml"',
                                                                         'terrain = "nowhere"').encode()),
    ("MPM: unknown soil preset", "mpm_soil.toml", mpm_case_text().replace('soil = "soil3"',
                                                                          'soil = "soil9"').encode()),
    ("MPM: soil friction angle 95 deg", "mpm_phi.toml", mpm_case_text().replace(
        'soil = "soil3"', 'soil = { preset = "soil3", friction_angle = 95.0 }').encode()),
    ("MPM: unknown resolution", "mpm_res.toml", mpm_case_text().replace('resolution = "coarse"',
                                                                        'resolution = "ultra"').encode()),
    ("MPM: frame_rate = -1", "mpm_fr.toml", mpm_case_text().replace("frame_rate = 40.0", "frame_rate = -1.0").encode()),
    ("MPM: contact law 'glue'", "mpm_contact.toml", mpm_case_text().replace(
        'resolution = "coarse"', 'resolution = "coarse"\ncontact = "glue"').encode()),
    ("a folder given as the case", "<folder>", b""),
    ("a file that does not exist", "<missing>", b""),
]


def run_file_trials(work: Path, fx: dict[str, Path]) -> list[dict]:
    d = work / "files"
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(fx["fx"] / "box.toml", d / "box.toml")
    before = _tree_digest(fx["done"])
    out = []
    for label, name, content in FILE_TRIALS:
        if name == "<folder>":
            path = fx["empty"]
        elif name == "<missing>":
            path = fx["nofile"]
        else:
            path = d / name
            path.write_bytes(content)
        r = _cli(["run", str(path), "--out", str(fx["done"]), "--no-progress"])
        intact = _tree_digest(fx["done"]) == before
        line = _one_line(r)
        ok = r.returncode == 2 and line is not None and "Traceback" not in r.stderr and intact
        if name == "bom.toml":  # valid apart from the mark: read; refused only because the folder holds a run
            ok = ok and "holds the files of a run" in (line or "")
        out.append({"set": "files", "label": label, "file": name, "rc": r.returncode, "line": line or r.stderr,
                    "folder_intact": intact, "ok": ok})
    return out


# ----------------------------------------------------------------------------- CLI values

#: (label, argv with {placeholders}): bad values of every option of every command
CLI_TRIALS: list[tuple[str, list[str]]] = [
    ("run --device banana", ["run", "{rigid}", "--out", "{new}", "--device", "banana"]),
    ("run --device cuda (no GPU)", ["run", "{rigid}", "--out", "{new}", "--device", "cuda"]),
    ("run --device cuda:7", ["run", "{rigid}", "--out", "{new}", "--device", "cuda:7"]),
    ("run --device ''", ["run", "{rigid}", "--out", "{new}", "--device", ""]),
    ("run --out ''", ["run", "{rigid}", "--out", ""]),
    ("run --out is a file", ["run", "{rigid}", "--out", "{file}"]),
    ("run --out under a file", ["run", "{rigid}", "--out", "{file}/sub"]),
    ("run --resolution on a rigid case", ["run", "{rigid}", "--out", "{new}", "--resolution", "coarse"]),
    ("run --resolution ultra", ["run", "{mpm}", "--out", "{new}", "--resolution", "ultra"]),
    ("run --frame-rate abc", ["run", "{mpm}", "--out", "{new}", "--frame-rate", "abc"]),
    ("run --frame-rate -1", ["run", "{mpm}", "--out", "{new}", "--frame-rate", "-1"]),
    ("run --frame-rate nan", ["run", "{mpm}", "--out", "{new}", "--frame-rate", "nan"]),
    ("run --duration 0", ["run", "{rigid}", "--out", "{new}", "--duration", "0"]),
    ("run --duration inf", ["run", "{rigid}", "--out", "{new}", "--duration", "inf"]),
    ("run --duration 1e9", ["run", "{rigid}", "--out", "{new}", "--duration", "1e9"]),
    ("run --checkpoint-interval -1", ["run", "{mpm}", "--out", "{new}", "--checkpoint-interval", "-1"]),
    ("run --checkpoint-wall-interval 0", ["run", "{mpm}", "--out", "{new}", "--checkpoint-wall-interval", "0"]),
    ("run --resume --overwrite", ["run", "{rigid}", "--out", "{new}", "--resume", "--overwrite"]),
    ("run --resume into an empty folder", ["run", "{rigid}", "--out", "{empty}", "--resume"]),
    ("run --no-settle on a rigid case", ["run", "{rigid}", "--out", "{new}", "--no-settle"]),
    ("run into another run's folder", ["run", "{mpm}", "--out", "{done}"]),
    ("run --resume of another case", ["run", "{mpm}", "--out", "{done}", "--resume"]),
    ("run -v -q together", ["run", "{rigid}", "--out", "{new}", "-v", "-q"]),
    ("run a case file that does not exist", ["run", "{nofile}", "--out", "{new}"]),
    ("check a folder", ["check", "{empty}"]),
    ("check a file that does not exist", ["check", "{nofile}"]),
    ("check --device banana", ["check", "{rigid}", "--device", "banana"]),
    ("check --device cuda (no GPU)", ["check", "{mpm}", "--device", "cuda"]),
    ("check --resolution on a soil file", ["check", "{soil}", "--resolution", "coarse"]),
    ("check --out holding another run", ["check", "{mpm}", "--out", "{done}"]),
    ("check --out is a file", ["check", "{rigid}", "--out", "{file}"]),
    ("matrix of a missing folder", ["matrix", "{fx}/nowhere", "--out", "{new}"]),
    ("matrix --workers 0", ["matrix", "{fx}", "--out", "{new}", "--workers", "0"]),
    ("matrix --workers 1.5", ["matrix", "{fx}", "--out", "{new}", "--workers", "1.5"]),
    ("matrix --retries -1", ["matrix", "{fx}", "--out", "{new}", "--retries", "-1"]),
    ("matrix --backend slurm", ["matrix", "{fx}", "--out", "{new}", "--backend", "slurm"]),
    ("matrix --device banana", ["matrix", "{fx}", "--out", "{new}", "--device", "banana"]),
    ("matrix --device cuda (no GPU)", ["matrix", "{fx}", "--out", "{new}", "--device", "cuda"]),
    ("matrix --frame-rate x", ["matrix", "{fx}", "--out", "{new}", "--frame-rate", "x"]),
    ("matrix --resolution ultra", ["matrix", "{fx}", "--out", "{new}", "--resolution", "ultra"]),
    ("matrix --address ''", ["matrix", "{fx}", "--out", "{new}", "--address", ""]),
    ("matrix --out is a file", ["matrix", "{fx}", "--out", "{file}"]),
    ("sweep-report of a missing folder", ["sweep-report", "{fx}/nowhere"]),
    ("sweep-report of a run folder", ["sweep-report", "{done}"]),
    ("stability of an MPM case", ["stability", "{mpm}", "--out", "{new}"]),
    ("stability --out is a file", ["stability", "{rigid}", "--out", "{file}"]),
    ("stability --slope-max 0", ["stability", "{rigid}", "--out", "{new}", "--slope-max", "0"]),
    ("stability --tol abc", ["stability", "{rigid}", "--out", "{new}", "--tol", "abc"]),
    ("stability --map-slopes 1,x", ["stability", "{rigid}", "--out", "{new}", "--map-slopes", "1,x"]),
    ("stability --map-vh -1", ["stability", "{rigid}", "--out", "{new}", "--map-vh", "-1"]),
    ("validate banana", ["validate", "banana", "--out", "{new}"]),
    ("validate --aspect -1", ["validate", "column-collapse", "--out", "{new}", "--aspect", "-1"]),
    ("validate --aspect abc", ["validate", "column-collapse", "--out", "{new}", "--aspect", "abc"]),
    ("validate --out ''", ["validate", "column-collapse", "--out", ""]),
    ("validate --device cuda (no GPU)", ["validate", "column-collapse", "--out", "{new}", "--device", "cuda"]),
    ("converge --levels ''", ["converge", "{mpm}", "--levels", "", "--out", "{new}"]),
    ("converge --levels ultra", ["converge", "{mpm}", "--levels", "coarse,ultra", "--out", "{new}"]),
    ("converge of a rigid case", ["converge", "{rigid}", "--levels", "coarse,paper", "--out", "{new}"]),
    ("converge --out is a file", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{file}"]),
    ("converge --device cuda (no GPU)", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}",
                                         "--device", "cuda"]),
    ("converge --duration 0", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}", "--duration", "0"]),
    ("converge --terrain nowhere", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}",
                                    "--terrain", "nowhere"]),
    ("converge --quantities banana", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}",
                                      "--quantities", "banana"]),
    ("converge --checks banana", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}",
                                  "--checks", "banana"]),
    ("converge --frame-rate -1", ["converge", "{mpm}", "--levels", "coarse,paper", "--out", "{new}",
                                  "--frame-rate", "-1"]),
    ("render a missing folder", ["render", "{fx}/nowhere"]),
    ("render a rigid run (no frames)", ["render", "{done}"]),
    ("render --field banana", ["render", "{frames}", "--field", "banana", "--out", "{new}"]),
    ("render --camera pad9", ["render", "{frames}", "--camera", "pad9", "--out", "{new}"]),
    ("render --fps 0", ["render", "{frames}", "--fps", "0", "--movie", "m.mp4", "--out", "{new}"]),
    ("render --time abc", ["render", "{frames}", "--time", "abc", "--out", "{new}"]),
    ("render --time 99 (after the run)", ["render", "{frames}", "--time", "99", "--out", "{new}"]),
    ("render --times 0.01,x", ["render", "{frames}", "--times", "0.01,x", "--out", "{new}"]),
    ("render --movie out.avi", ["render", "{frames}", "--movie", "out.avi", "--out", "{new}"]),
    ("render --out is a file", ["render", "{frames}", "--out", "{file}"]),
    ("render --time and --times", ["render", "{frames}", "--time", "0.1", "--times", "0.1,0.2", "--out", "{new}"]),
]


def cli_argv(argv: list[str], fx: dict[str, Path], new: Path) -> list[str]:
    return [a.format(new=new, **{k: str(v) for k, v in fx.items()}) for a in argv]


def run_cli_trials(work: Path, fx: dict[str, Path], call=None) -> list[dict]:
    """Every :data:`CLI_TRIALS` entry through ``call(argv)`` -> an object with
    ``returncode``, ``stdout`` and ``stderr`` (default: a new ``python3 -m
    regolith_sim.cli`` process; the tests pass an in-process call of ``cli.main``)."""
    call = call or _cli
    out = []
    before = _tree_digest(fx["done"])
    for i, (label, argv) in enumerate(CLI_TRIALS):
        new = work / "cli" / f"out_{i:02d}"
        args = cli_argv(argv, fx, new)
        r = call(args + (["--no-progress"] if args[0] in ("run", "stability", "matrix") else []))
        line = _one_line(r)
        made = new.exists()
        ok = (r.returncode in (2, 4) and line is not None and "Traceback" not in r.stderr + r.stdout
              and "internal error" not in r.stderr and not made and _tree_digest(fx["done"]) == before)
        out.append({"set": "cli", "label": label, "argv": args, "rc": r.returncode, "line": line or r.stderr,
                    "folder_made": made, "ok": ok})
    return out


# ----------------------------------------------------------------------------- kills


def run_kill_trials(work: Path, n: int, seed: int) -> list[dict]:
    d = work / "kills"
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    (d / "box.toml").write_text((ROOT / "terrains" / "lander_box.toml").read_text()
                                .replace("enabled = true", "enabled = false"))
    cases = {"rigid": d / "rigid.toml", "mpm": d / "mpm.toml"}
    cases["rigid"].write_text(rigid_case_text(duration=8.0, rate=200.0))
    cases["mpm"].write_text(mpm_case_text(duration=0.5, frame_rate=40.0))
    refs, walls = {}, {}
    for kind, case in cases.items():
        ref = d / f"ref_{kind}"
        proc = subprocess.Popen([PY, "-m", "regolith_sim.cli", "run", str(case), "--out", str(ref), "--no-progress",
                                 "-q"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t_claim = _wait_for(ref / "run.json", proc)
        t_summary = _wait_for(ref / "summary.json", proc)
        proc.communicate(timeout=900)
        walls[kind] = 1.2 * (t_summary - t_claim)  # from taking the folder to a little after the steps
        refs[kind] = _result_digest(ref)
    rng = np.random.default_rng(seed)
    sigs = [signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGTERM, signal.SIGKILL]
    trials = []
    for k in range(n):
        kind = "rigid" if k % 2 == 0 else "mpm"
        sig = sigs[int(rng.integers(len(sigs)))]
        early = k < 2  # two kills while the interpreter starts, before the run takes its folder
        at = (0.5 + k) if early else float(rng.uniform(0.0, 1.0)) * walls[kind]
        out = d / f"run_{k:02d}_{kind}"
        proc = subprocess.Popen([PY, "-m", "regolith_sim.cli", "run", str(cases[kind]), "--out", str(out),
                                 "--no-progress"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
        t0 = time.monotonic() if early else _wait_for(out / "run.json", proc)
        while time.monotonic() - t0 < at and proc.poll() is None:
            time.sleep(0.01)
        finished_first = proc.poll() is not None
        t_sent = time.time()
        if not finished_first:
            proc.send_signal(sig)
        err = proc.communicate(timeout=600)[1]
        rec = _record(out)
        stopped = {"rc": proc.returncode, "line": _one_line_text(err), "status": rec.get("status"),
                   "time_reached_s": rec.get("time_reached_s"), "checkpoint": (out / "checkpoint.npz").is_file(),
                   "temporary_files": len(_temporary(out)),
                   # a run that took the signal and ended complete says why: the signal came after its last step
                   "after_last_step": "arrived after the last step" in err,
                   "complete_before_signal": rec.get("status") == "complete"
                   and (out / "run.json").stat().st_mtime <= t_sent}
        resume = _cli(["run", str(cases[kind]), "--out", str(out), "--no-progress", "--resume"])
        steps = [("resume", resume.returncode, _one_line_text(resume.stderr))]
        if resume.returncode != 0:
            again = _cli(["run", str(cases[kind]), "--out", str(out), "--no-progress", "--overwrite"])
            steps.append(("overwrite", again.returncode, _one_line_text(again.stderr)))
        same = _result_digest(out) == refs[kind]
        trial = {"set": "kills", "trial": k, "case": kind, "signal": signal.Signals(sig).name,
                 "at_wall_s": round(at, 2), "of_wall_s": round(walls[kind], 2), "from": "start" if early else "folder",
                 "finished_first": finished_first, "stopped": stopped, "then": steps, "same_as_uninterrupted": same,
                 "temporary_files_after": len(_temporary(out)), "final_status": _record(out).get("status")}
        trial["ok"] = kill_ok(trial)
        trials.append(trial)
        print(f"kill {k}: {kind} {signal.Signals(sig).name} at {at:.1f} s -> rc {proc.returncode}, "
              f"{stopped['status']} t={stopped['time_reached_s']}, then {steps}, same={same}", flush=True)
    return trials


def kill_ok(r: dict) -> bool:
    """Whether a stopped run gave what is wanted: the signal's exit status with one line
    saying how to go on (SIGKILL: -9), or, where the signal came after the last step (the
    run says so) or after the run was complete, a complete run (0); then, after the
    resume, the uninterrupted run's result, no temporary file, the record ``complete``."""
    s = r["stopped"]
    want = {"SIGINT": 130, "SIGTERM": 143, "SIGKILL": -9}[r["signal"]]
    line = s.get("line") or ""
    if r["finished_first"]:
        stop_ok = True
    elif s["rc"] == 0 and s["status"] == "complete":  # a signal that went unheeded is a defect
        stop_ok = bool(s.get("after_last_step") or s.get("complete_before_signal"))
    elif r["signal"] == "SIGKILL":
        stop_ok = s["rc"] == want
    elif s["status"] is None:  # before the run took its folder: nothing of it exists
        stop_ok = s["rc"] == want and "stopped outside a run" in line
    else:
        stop_ok = s["rc"] == want and ("--resume" in line or "--overwrite" in line)
    return (stop_ok and r["same_as_uninterrupted"] and r.get("temporary_files_after", 0) == 0
            and r.get("final_status", "complete") == "complete")


# ----------------------------------------------------------------------------- helpers


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 600.0) -> float:
    """The time ``path`` appeared (polled every 5 ms), or when ``proc`` ended without it."""
    t0 = time.monotonic()
    while not path.exists() and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.005)
    return time.monotonic()


def _cli(argv: list[str], check: bool = False) -> subprocess.CompletedProcess:
    r = subprocess.run([PY, "-m", "regolith_sim.cli", *argv], cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    if check and r.returncode != 0:
        raise RuntimeError(f"{argv}: {r.stderr}")
    return r


def _one_line_text(err: str) -> str | None:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    return lines[0] if len(lines) == 1 else None


def _one_line(r: subprocess.CompletedProcess) -> str | None:
    return _one_line_text(r.stderr)


def _record(out: Path) -> dict:
    try:
        return json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return {}


def _temporary(out: Path) -> list[Path]:
    return [p for p in out.rglob(".*") if p.name.endswith(".tmp")] if out.exists() else []


def _tree_digest(d: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        h.update(str(p.relative_to(d)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def _result_digest(out: Path) -> str:
    """timeseries.csv, summary.json without wall times, and the VTK frames."""
    h = hashlib.sha256()
    if (out / "timeseries.csv").is_file():
        h.update((out / "timeseries.csv").read_bytes())
    try:
        s = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        s = {}
    s.pop("wall_time_s", None), s.pop("wall_time_parts_s", None)
    h.update(json.dumps(s, sort_keys=True).encode())
    for p in sorted((out / "vtk").glob("*")) if (out / "vtk").is_dir() else []:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def markdown(results: list[dict]) -> str:
    lines = []
    files = [r for r in results if r["set"] == "files"]
    if files:
        lines += [f"### Malformed input files ({len(files)}; `regolith run FILE --out DONE`, DONE the folder of a "
                  "complete run)", "", "| # | input | exit | what it said | DONE intact |", "|---|---|---|---|---|"]
        for i, r in enumerate(files, 1):
            lines.append(f"| {i} | {r['label']} | {r['rc']} | `{_md(r['line'])}` | "
                         f"{'yes' if r['folder_intact'] else '**no**'} |")
        lines.append("")
    cli = [r for r in results if r["set"] == "cli"]
    if cli:
        lines += [f"### Bad command-line values ({len(cli)})", "", "| # | command | exit | what it said | folder made |",
                  "|---|---|---|---|---|"]
        for i, r in enumerate(cli, 1):
            lines.append(f"| {i} | `{r['label']}` | {r['rc']} | `{_md(r['line'])}` | "
                         f"{'**yes**' if r['folder_made'] else 'no'} |")
        lines.append("")
    kills = [r for r in results if r["set"] == "kills"]
    if kills:
        lines += [f"### Runs stopped at random times ({len(kills)})", "",
                  "| # | run | signal | at (s of wall time) | exit | status, time reached | checkpoint | then | "
                  "result = uninterrupted |", "|---|---|---|---|---|---|---|---|---|"]
        # "at": s after the run took its folder, of 1.2 x the uninterrupted run's time from there to its
        # summary (after the interpreter's start for the first two kills)
        for r in kills:
            s = r["stopped"]
            then = "; ".join(f"{a}: {rc}" for a, rc, _ in r["then"])
            t = s["time_reached_s"]
            st = f"{s['status']}" + (f", t = {t:.3g} s" if isinstance(t, (int, float)) else "")
            if r["finished_first"]:
                st += " (ended before the signal; none sent)"
            elif s["status"] is None:
                st = "no run yet (stopped before it took its folder)"
            elif s["rc"] == 0 and s["status"] == "complete":
                st += (" (signal after the last step)" if s.get("after_last_step") else
                       " (signal after the run was complete)" if s.get("complete_before_signal") else
                       " (**signal unheeded**)")
            at = (f"{r['at_wall_s']} after start" if r.get("from") == "start"
                  else f"{r['at_wall_s']} of {r['of_wall_s']}")
            lines.append(f"| {r['trial']} | {r['case']} | {r['signal']} | {at} | "
                         f"{s['rc']} | {st} | {'yes' if s['checkpoint'] else 'no'} | {then} | "
                         f"{'yes' if r['same_as_uninterrupted'] else '**no**'} |")
        lines.append("")
    return "\n".join(lines)


def _md(text: str | None) -> str:
    t = (text or "").replace("|", "\\|").replace("`", "'")
    return t if len(t) < 260 else t[:257] + "..."


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", required=True, type=Path, help="scratch folder")
    ap.add_argument("--kills", type=int, default=24)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--only", default="files,cli,kills")
    args = ap.parse_args(argv)
    sets = set(args.only.split(","))
    args.work.mkdir(parents=True, exist_ok=True)
    results: list[dict] = []
    fx = make_fixtures(args.work)
    if "files" in sets:
        results += run_file_trials(args.work, fx)
    if "cli" in sets:
        shutil.rmtree(args.work / "cli", ignore_errors=True)
        results += run_cli_trials(args.work, fx)
    if "kills" in sets:
        results += run_kill_trials(args.work, args.kills, args.seed)
    (args.work / "trials.json").write_text(json.dumps(results, indent=1, default=str))
    (args.work / "trials.md").write_text(markdown(results))
    bad = [r for r in results if not r["ok"]]
    for r in bad:
        print("NOT AS WANTED:", json.dumps(r, default=str)[:600])
    print(f"{len(results)} trials, {len(bad)} not as wanted; tables in {args.work / 'trials.md'}")
    return 1 if bad else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
