"""Damaged stores: a flipped byte in any chunk (CRC-32C, format 2) or a missing chunk is found by
``uqdrill status --verify``, and ``--resume`` runs the realisations of the damaged chunk again
(their inputs regenerated where an input chunk is damaged): the store then equals the
undamaged one bit for bit. Stores of format 1 (no checksums) are read, resumed and extended."""

from __future__ import annotations

import json
import shutil
import textwrap

import pytest
import zarr
from fault_helpers import assert_same_store, store_arrays, write_file

from uqdrill.cli import main
from uqdrill.study import load_study, run
from uqdrill.study.sampling import generate

STUDY = textwrap.dedent('''
    import chaospy
    import numpy as np
    from uqdrill.study import Study

    GRID = np.linspace(0.0, 1.0, 4)

    def model(v):
        if v["a"] > 0.9:
            raise ValueError("too large")
        return {"y": v["a"] + v["b"], "curve": v["b"] * GRID}

    study = Study(name="damage", model=model, random={"a": chaospy.Uniform(0, 1), "b": chaospy.Uniform(1, 2)},
                  qois=["y"], series={"curve": {"dim": "x", "grid": GRID}}, rule="latin_hypercube", n_samples=32,
                  seed=3)
''')


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("damage")
    study_file = write_file(d / "damage_study.py", STUDY)
    study = load_study(study_file)
    ref = d / "ref.zarr"
    run(study, store=ref, scheduler="synchronous", chunk_size=16, echo=lambda m: None)
    run(study, store=ref, scheduler="synchronous", n_samples=48, echo=lambda m: None)  # a second LHS block
    return d, study_file, ref


def _chunk_file(store, name, c):
    g = zarr.open_group(store, mode="r")
    key = g[name].metadata.encode_chunk_key((c,) + (0,) * (g[name].ndim - 1))
    return store / name / key


def _flip(path):
    b = bytearray(path.read_bytes())
    b[len(b) // 2] ^= 0x5A
    path.write_bytes(bytes(b))


CASES = [("a", 1, "flip"), ("b", 2, "flip"), ("y", 0, "flip"), ("curve", 1, "flip"), ("status", 2, "flip"),
         ("error", 2, "flip"), ("warning", 0, "flip"), ("sample_block", 1, "flip"), ("replicate", 0, "flip"),
         ("realization", 1, "flip"), ("x", 0, "flip"), ("finished_at", 1, "flip"),
         ("y", 1, "delete"), ("a", 0, "delete"), ("sample_block", 2, "delete"), ("status", 1, "delete")]


@pytest.mark.parametrize("name,c,how", CASES, ids=[f"{h}-{n}-{c}" for n, c, h in CASES])
def test_a_damaged_chunk_is_found_by_verify_and_run_again_by_resume(reference, capsys, name, c, how):
    d, study_file, ref = reference
    store = d / f"{how}-{name}-{c}.zarr"
    shutil.copytree(ref, store)
    f = _chunk_file(store, name, c)
    assert f.is_file()
    _flip(f) if how == "flip" else f.unlink()
    assert main(["status", str(store), "--verify"]) == 1
    out = capsys.readouterr().out
    kind = "missing" if how == "delete" else "unreadable: ValueError: Stored and computed checksum do not match"
    assert f"  {name} chunk {c}" in out and kind in out, out
    assert "--resume" in out and "CRC-32C checksums" in out
    rc = main(["run", str(study_file), "--store", str(store), "--resume", "--scheduler", "synchronous",
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert f"{name} chunk {c}" in err and "are pending again and will be run again" in err
    assert_same_store(store, ref)
    assert main(["status", str(store), "--verify"]) == 0
    assert "no damage" in capsys.readouterr().out


def test_report_and_status_on_a_damaged_store_say_so_in_one_line(reference, capsys):
    d, study_file, ref = reference
    store = d / "report.zarr"
    shutil.copytree(ref, store)
    _flip(_chunk_file(store, "y", 1))
    _flip(_chunk_file(store, "status", 2))
    rc = main(["report", str(store), "--out", str(d / "rep"), "--no-bootstrap"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"uqdrill report: error: store {str(store)!r} has a damaged chunk") and "--verify" in err
    assert main(["status", str(store)]) == 0  # counts what it can read, says what it cannot
    out = capsys.readouterr().out
    assert "damaged  unreadable chunks (status realisations 32-47)" in out and "total    48" in out


def test_verify_reads_every_chunk_of_the_committed_rows(reference):
    from uqdrill.store import Store
    from uqdrill.store.verify import verify

    d, _, ref = reference
    rep = verify(Store.open(ref, writable=False))
    assert rep.ok and rep.format == 2
    on_disk = sum(1 for k in store_arrays(ref) for p in (ref / k / "c").rglob("*") if p.is_file())
    assert rep.chunks == on_disk and rep.arrays == len(store_arrays(ref))
    # format 2 writes every chunk: 3 row chunks of each realisation array, 1 of the grid
    assert on_disk == 3 * (len(store_arrays(ref)) - 1) + 1


def _format1_store(study, path, n, chunk=16):
    """A store as uqdrill wrote it before format 2: no checksums, chunks equal to the fill value
    not written, the legacy study hash, no code identity, no sample blocks."""
    from uqdrill.store.creation import creation_dataset as _dataset

    ds, enc = _dataset(study.store_layout(), generate(study, 0, n, block=0), chunk, "0.1.0")
    for v in enc.values():
        v.pop("compressors", None)
    ds.attrs.update({"uqdrill_store_format": 1, "uqdrill_study_hash": study.legacy_hash})
    for k in ("uqdrill_code", "sample_blocks"):
        ds.attrs.pop(k, None)
    ds.to_zarr(path, mode="w-", compute=False, consolidated=False, zarr_format=3, encoding=enc)


def test_a_format_1_store_is_resumed_extended_and_verified_as_far_as_it_can_be(reference, capsys):
    d, study_file, ref = reference
    study = load_study(study_file)
    old = d / "format1.zarr"
    _format1_store(study, old, 32)
    codecs = json.loads((old / "y" / "zarr.json").read_text())["codecs"]
    assert [c["name"] for c in codecs] == ["bytes", "zstd"]
    lines: list[str] = []
    run(study, store=old, scheduler="synchronous", resume=True, echo=lines.append)
    ds = run(study, store=old, scheduler="synchronous", n_samples=48, echo=lines.append)
    g = zarr.open_group(old, mode="r")
    assert g.attrs["uqdrill_store_format"] == 1 and "uqdrill_code" in g.attrs  # the code is recorded from now on
    a, b = store_arrays(old), store_arrays(ref)
    for k in ("a", "b", "y", "curve", "status", "error", "sample_block", "replicate", "realization", "x"):
        assert a[k][2] == b[k][2], k
    assert (ds.status.values != 0).all()
    assert main(["status", str(old), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "store format 1, no checksums: only undecodable or missing chunks are found" in out
    (old / "a" / "c" / "1").unlink()  # a missing input chunk (NaN inputs) is found in format 1 too
    assert main(["status", str(old), "--verify"]) == 1
    assert "a chunk 1 (realisations 16-31): missing" in capsys.readouterr().out
