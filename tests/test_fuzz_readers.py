"""Fuzzing the readers through the command line: damaged files never crash accelcal.

A small corpus (a simulated .cwa written by `accelcal.simulate.write_cwa`, the same samples
as CSV, TSV, .csv.gz, Parquet and NPY tables, and, when ../shared/realdata is present, its
small .cwa, GENEActiv .bin and ActiGraph .gt3x files) is mutated at random: bytes flipped or set, a
block duplicated, zeroed or set to 0xFF, the file cut short or followed by a copy of itself
or of a part (for .gt3x files, also inside log.bin, zipped again). Each mutant goes
through ``accelcal still`` and ``accelcal calibrate -o``, as a user would run them, and
whatever it holds the rules of the command line must hold:

- the exit code is 0 (read, maybe with warnings), 2 (bad input) or 3 (the data cannot
  support the request);
- stderr is ``accelcal: warning: ...`` lines, then on failure exactly one line that starts
  with ``accelcal: error:``; never a Python traceback;
- a failed ``calibrate`` leaves no output file (nor a temporary one) behind;
- the input file is not modified.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import io
import random
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from accelcal import simulate
from accelcal.cli import run
from accelcal.io import write_table
from helpers import REAL

# small real files (tens of kB), when the folder is there: every reader and its variants
REAL_FILES = [
    "GGIRread/ax3_testfile.cwa",  # AX3, packed
    "scikit-digital-health/ax6_sample.cwa",  # AX6, 16-bit with gyroscope
    "actfast/geneactiv.bin",
    "scikit-digital-health/gnactv_sample.bin",
    "GGIR/actigraph_testfile.gt3x",  # ACTIVITY records, stored: read as actfast
    "wristpy/example_actigraph.gt3x",  # deflated
    "pygt3x/ISM_Enabled.gt3x",  # ACTIVITY2 with idle sleep: read as pygt3x
]
KINDS = ("flip", "set", "duplicate", "zero", "0xff", "truncate", "append copy", "append part")


@functools.cache
def corpus_bytes() -> dict[str, bytes]:
    """File name -> bytes of every file to mutate (built once; not a fixture, so that
    hypothesis does not print 1 MB of bytes with a failing example)."""
    sim = simulate.lab_session(simulate.random_sensor("g", rng=11), n_poses=12, fs=25.0,
                               rng=11)
    with tempfile.TemporaryDirectory() as folder:
        cwa = simulate.write_cwa(Path(folder) / "sim.cwa", sim.recording).read_bytes()
    out = {SIMULATED[0]: cwa}
    rec = sim.recording
    rows = "".join(f"{t:.2f},{x:.5f},{y:.5f},{z:.5f}\n"
                   for t, (x, y, z) in zip(np.arange(len(rec)) / rec.fs, rec.acc, strict=True))
    out["sim.csv"] = ("time,x,y,z\n" + rows).encode()
    out["sim.tsv"] = out["sim.csv"].replace(b",", b"\t")
    out["sim.csv.gz"] = gzip.compress(out["sim.csv"], mtime=0)
    with tempfile.TemporaryDirectory() as folder:  # binary tables: Parquet pages, NPY header
        pq_path, npy_path = Path(folder) / "sim.parquet", Path(folder) / "sim.npy"
        write_table(pq_path, rec)
        np.save(npy_path, np.column_stack([np.arange(len(rec)) / rec.fs, rec.acc]))
        out["sim.parquet"], out["sim.npy"] = pq_path.read_bytes(), npy_path.read_bytes()
    for rel in REAL_FILES:
        if (REAL / rel).is_file():
            out[Path(rel).name] = (REAL / rel).read_bytes()
    return out


@pytest.fixture
def corpus() -> dict[str, bytes]:
    return corpus_bytes()


@st.composite
def mutations(draw: st.DrawFn) -> list[tuple[str, float, int, int]]:
    """One to three (kind, where as a share of the file, block length, byte value).

    Places, lengths and values come from a `random.Random` seeded by hypothesis: spread
    over the whole file, where hypothesis' own numbers would favour the edges (the header,
    which most readers refuse at once).
    """
    rnd = random.Random(draw(st.integers(0, 2**32 - 1)))
    kinds = draw(st.lists(st.sampled_from(KINDS), min_size=1, max_size=3))
    return [(k, rnd.random(), rnd.randint(1, 4096), rnd.randint(0, 255)) for k in kinds]


def mutate(data: bytes, ops: list[tuple[str, float, int, int]]) -> bytes:
    b = bytearray(data)
    for kind, where, length, value in ops:
        if not b:
            break
        i = min(int(where * len(b)), len(b) - 1)
        block = slice(i, i + length)
        if kind == "flip":
            b[i] ^= 1 << (value % 8)
        elif kind == "set":
            b[i] = value
        elif kind == "duplicate":
            b[i + length : i + length] = b[block]
        elif kind in ("zero", "0xff"):
            b[block] = (b"\0" if kind == "zero" else b"\xff") * len(b[block])
        elif kind == "truncate":
            del b[i:]
        elif kind == "append copy":
            b.extend(bytes(b))
        else:
            b.extend(bytes(b[block]))
    return bytes(b)


def check_run(capfd: pytest.CaptureFixture[str], argv: list[str]) -> int:
    """Run the command line; assert its rules on the exit code and the two streams."""
    code = run(argv)
    out, err = capfd.readouterr()
    assert code in (0, 2, 3), (code, err)
    assert "Traceback" not in out + err, err
    lines = err.splitlines()
    errors = [line for line in lines if not line.startswith("accelcal: warning: ")]
    if code:
        assert len(errors) == 1 and errors[0].startswith("accelcal: error: "), err
        assert lines[-1] == errors[0], err
    else:
        assert errors == [], err
    return code


def check_file(capfd, folder: Path, name: str, data: bytes) -> str:
    path = folder / name
    path.write_bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    found = check_run(capfd, ["still", str(path)])
    out = folder / "calibration.json"
    code = check_run(capfd, ["calibrate", str(path), "-o", str(out)])
    left = sorted(p.name for p in folder.iterdir())
    assert left == sorted([name, *(["calibration.json"] if code == 0 else [])]), left
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    for p in folder.iterdir():
        p.unlink()
    return f"{name}: still exit {found}, calibrate exit {code}"


def fuzz(examples: int) -> settings:
    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


SIMULATED = ["sim.cwa", "sim.csv", "sim.tsv", "sim.csv.gz", "sim.parquet", "sim.npy"]
PRESENT = [Path(rel).name for rel in REAL_FILES if (REAL / rel).is_file()]
DEVICE_FILES = [n for n in SIMULATED + PRESENT if n.endswith((".cwa", ".bin", ".gt3x"))]
TABLES = [n for n in SIMULATED if n not in DEVICE_FILES]


def mutate_log(data: bytes, ops: list[tuple[str, float, int, int]]) -> bytes:
    """A .gt3x whose log.bin (uncompressed) is mutated, in a sound zip: the records reach
    the decoder, where damage to the zip itself is refused before them."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        members = [(i, z.read(i.filename)) for i in z.infolist()]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for info, body in members:
            z.writestr(info, mutate(body, ops) if info.filename == "log.bin" else body)
    return out.getvalue()


@fuzz(110)
@given(name=st.sampled_from(DEVICE_FILES), ops=mutations(), inside=st.booleans())
def test_mutated_device_files(tmp_path_factory, capfd, name, ops, inside):
    data = corpus_bytes()[name]
    data = mutate_log(data, ops) if inside and name.endswith(".gt3x") else mutate(data, ops)
    event(check_file(capfd, tmp_path_factory.mktemp("fuzz"), name, data))


@fuzz(60)
@given(name=st.sampled_from(TABLES), ops=mutations())
def test_mutated_tables(tmp_path_factory, capfd, name, ops):
    data = mutate(corpus_bytes()[name], ops)
    event(check_file(capfd, tmp_path_factory.mktemp("fuzz"), name, data))


@pytest.mark.parametrize("kind", ["append copy", "truncate", "duplicate", "zero"])
def test_each_mutation_of_the_simulated_file(corpus, tmp_path, capfd, kind):
    # every kind once on the file that needs no real data, at a fixed place
    data = mutate(corpus["sim.cwa"], [(kind, 0.5, 2048, 0)])
    assert data != corpus["sim.cwa"]
    check_file(capfd, tmp_path, "sim.cwa", data)


def test_the_unmodified_corpus_reads(corpus, tmp_path, capfd):
    # the baseline: every file of the corpus reads (the real ones hold a single orientation
    # or too few poses to calibrate, which is exit 3), and the simulated ones calibrate
    for name, data in corpus.items():
        found = check_file(capfd, tmp_path, name, data)
        assert found.startswith(f"{name}: still exit 0, calibrate exit "), found
        if name.startswith("sim."):
            assert found.endswith("calibrate exit 0"), found
