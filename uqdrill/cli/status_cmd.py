"""``uqdrill status STORE``: progress of a study store (counts by status, rate, ETA)."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser("status", help="show the progress of a study store: counts, failures, rate, ETA",
                              description="Counts of pending / ok / failed realisations, the most common "
                                          "failure messages, the rate of the last run, the driver holding "
                                          "the store's lock and, while it runs, an ETA. Safe to use while "
                                          "`uqdrill run` writes the store. With --verify every chunk is read "
                                          "back (checksums): damaged or missing chunks are listed and the "
                                          "exit status is 1; `uqdrill run STUDY.py --resume` runs their "
                                          "realisations again.")
    p.add_argument("store", metavar="STORE", help="zarr store written by `uqdrill run`, or the folder of a "
                                                  "multifidelity study (results/<name>.mf: each of its stores)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--verify", action="store_true",
                   help="read every chunk back and check its checksum; exit status 1 if any is damaged or missing")
    p.set_defaults(func=main)


def main(args) -> int:
    from pathlib import Path

    from uqdrill.store.status import format_status, format_verify, status

    if not Path(args.store).exists():
        raise FileNotFoundError(f"store {args.store!r} does not exist")
    from uqdrill.study.mf_report import is_multifidelity_folder

    if is_multifidelity_folder(args.store):
        return _status_multifidelity(Path(args.store), args)
    st = status(args.store, verify=args.verify)
    if args.json:
        print(json.dumps(st, indent=2, default=str))
    else:
        print(format_status(st))
        if args.verify:
            print(format_verify(st["verify"]))
    if args.verify and not st["verify"]["ok"]:
        return 1
    return 0


def _status_multifidelity(folder, args) -> int:
    """Every store of a multifidelity study's folder (the high-fidelity one first) and its phase."""
    from uqdrill.store.status import format_status, format_verify, status
    from uqdrill.study.mf_estimates import HIGH
    from uqdrill.study.mf_report import phase

    stores = sorted(folder.glob("*.zarr"), key=lambda p: (p.stem != HIGH, p.name))
    states = {p.stem: status(p, verify=args.verify) for p in stores}
    ph = phase(folder)
    if args.json:
        print(json.dumps({"phase": ph, "stores": states}, indent=2, default=str))
    else:
        print(f"multifidelity study {folder}: phase {ph} (pilot -> allocation -> estimated)")
        for name, st in states.items():
            print(f"\n== {name}")
            print(format_status(st))
            if args.verify:
                print(format_verify(st["verify"]))
    return 1 if args.verify and not all(st["verify"]["ok"] for st in states.values()) else 0
