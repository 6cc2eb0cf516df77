"""``sfo-repro objects``: inspect and export the object sets."""

from __future__ import annotations

import argparse

SET_CHOICES_HELP = ("object set: 'sfo' (1929 synthetic SFOs), 'egad' (100 objects made with EGAD's method, "
                    "rebuilt from shipped genomes) or 'egad_prisms' (the earlier 100 unions of convex prisms)")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "objects",
        help="inspect, export or (egad) re-evolve the object sets (sfo, egad, egad_prisms)",
        description="Inspect or export the generated object sets. The first use builds the set "
        "(deterministically) and caches it under the cache directory.",
    )
    sub = p.add_subparsers(dest="objects_command", metavar="ACTION")
    info = sub.add_parser("info", help="print the set's size, hash and per-object properties",
                          description="Print the set's size, hash and per-object properties.")
    info.add_argument("--set", dest="set_name", required=True, metavar="NAME", help=SET_CHOICES_HELP)
    info.add_argument("--json", action="store_true", help="print the full JSON record instead of a summary")
    info.set_defaults(func=_info)
    exp = sub.add_parser("export", help="write one OBJ per object and properties.csv",
                         description="Write <name>.obj per object and properties.csv into DIR: for 'egad' the "
                         "object's mesh (one watertight surface, on which complexity and difficulty were "
                         "measured), otherwise the convex parts as OBJ groups. Existing files are never overwritten.")
    exp.add_argument("--set", dest="set_name", required=True, metavar="NAME", help=SET_CHOICES_HELP)
    exp.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    exp.set_defaults(func=_export)
    evo = sub.add_parser(
        "evolve", help="re-run EGAD's MAP-Elites search and write a genome file",
        description="Re-run EGAD's search (NEAT-evolved CPPNs, MAP-Elites over 25 x 25 complexity x difficulty "
        "cells) and write the chosen genomes (4 per complexity cell from the hardest difficulty row) as JSON. "
        "Seeded and resumable: the checkpoint (DIR/checkpoint.json) is rewritten after every generation, and "
        "running the same command again continues from it. About 20-35 s per generation on one core. "
        "The shipped set is never replaced: point build_egad_set at the written file to use it.")
    evo.add_argument("--set", dest="set_name", default="egad", choices=["egad"], help="only 'egad' is evolved")
    evo.add_argument("--generations", type=int, default=2000, metavar="N",
                     help="stop after generation N (counted from 0; EGAD ran 2000, the default)")
    evo.add_argument("--seed", type=int, default=None, metavar="S", help="search seed (default 200301314)")
    evo.add_argument("--out", required=True, metavar="DIR",
                     help="folder for checkpoint.json and egad_genomes.json (created if missing)")
    evo.add_argument("--workers", type=int, default=1, metavar="W",
                     help="processes evaluating meshes (results do not depend on it; default 1)")
    evo.add_argument("--no-progress", action="store_true", help="no progress bar")
    evo.set_defaults(func=_evolve)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def object_record(obj) -> dict:
    """The JSON record of one object (what ``objects info --json`` lists)."""
    return {
        "id": obj.id, "name": obj.name, "source": obj.source,
        "complexity_level": obj.complexity_level, "difficulty": obj.difficulty,
        "mass": obj.mass, "friction": obj.friction,
        "extent_m": [float(x) for x in obj.extents],
        "parts": len(obj.parts), "faces": int(len(obj.faces)),
        "complexity_bits": obj.extra.get("complexity"), "kind": obj.extra.get("kind"),
        "difficulty_cell": obj.extra.get("difficulty_cell"),
    }


def _info(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from sfo_repro.objects.sets import load_object_set

    s = load_object_set(args.set_name)
    if args.json:
        print(json.dumps({"set": s.name, "count": len(s), "hash": s.hash, "objects": [object_record(o) for o in s.objects]}))
        return 0
    ext = np.array([o.extents.max() for o in s.objects])
    mass = np.array([o.mass for o in s.objects])
    print(f"set {s.name}: {len(s)} objects, hash {s.hash}")
    print(f"  largest extent {ext.min():.3f} - {ext.max():.3f} m, mass {mass.min():.3f} - {mass.max():.3f} kg")
    print(f"  parts per object {min(len(o.parts) for o in s)} - {max(len(o.parts) for o in s)}, "
          f"union faces {min(len(o.faces) for o in s)} - {max(len(o.faces) for o in s)}")
    levels = [o.complexity_level for o in s.objects if o.complexity_level is not None]
    if levels:
        print(f"  complexity levels {min(levels)} - {max(levels)} ({len(set(levels))} levels)")
    rows = [o.extra.get("difficulty_cell") for o in s.objects]
    if levels and all(r is not None for r in rows):
        from collections import Counter

        per = Counter(levels)
        hard = Counter(lv for lv, r in zip(levels, rows) if r == 0)
        print("  per complexity level: objects (of which from the hardest difficulty row)")
        print("   " + " ".join(f"{lv}:{per.get(lv, 0)}({hard.get(lv, 0)})" for lv in range(25)))
        short = [lv for lv in range(25) if hard.get(lv, 0) < 4]
        if short:
            print(f"  shortfall: {len(short)} levels have fewer than 4 objects from the hardest row: {short}")
    return 0


def _export(args: argparse.Namespace) -> int:
    import csv
    from pathlib import Path

    from sfo_repro.errors import UserInputError
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.paths import writable_dir

    out = Path(args.out)
    writable_dir(out)
    s = load_object_set(args.set_name)
    targets = [out / f"{o.name}.obj" for o in s.objects] + [out / "properties.csv"]
    clash = [t for t in targets if t.exists()]
    if clash:
        raise UserInputError(f"refusing to overwrite {len(clash)} existing file(s) in {out}, e.g. {clash[0].name}")
    try:
        for o, path in zip(s.objects, targets):
            _write_obj(o, path)
        with open(targets[-1], "x", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["id", "name", "source", "mass_kg", "friction", "complexity_level", "difficulty",
                        "extent_x_m", "extent_y_m", "extent_z_m", "parts", "faces"])
            for o in s.objects:
                e = o.extents
                w.writerow([o.id, o.name, o.source, repr(o.mass), repr(o.friction),
                            "" if o.complexity_level is None else o.complexity_level,
                            "" if o.difficulty is None else repr(o.difficulty),
                            repr(float(e[0])), repr(float(e[1])), repr(float(e[2])), len(o.parts), len(o.faces)])
    except PermissionError as exc:
        raise UserInputError(f"cannot write into {out}: {exc.strerror}") from None
    print(f"wrote {len(s)} OBJ files and properties.csv to {out}")
    return 0


def _evolve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sfo_repro.objects import evolve
    from sfo_repro.paths import writable_dir

    out = Path(args.out)
    writable_dir(out)
    seed = evolve.EGAD_SEED if args.seed is None else args.seed
    state = evolve.run_search(out / "checkpoint.json", args.generations, seed=seed, progress=not args.no_progress,
                              workers=args.workers)
    chosen, short = evolve.select_objects(state["pool"])
    record = evolve.genome_file_record(state, chosen, short)
    evolve._write_json(out / "egad_genomes.json", record)
    print(f"{state['generation']} generations in {record['search_seconds']:.0f} s; pool {record['pool_size']} meshes "
          f"in {record['cells_filled']} cells; hardest row holds {len(record['hardest_row_filled'])} of 25 "
          f"complexity cells; wrote {len(chosen)} genomes to {out / 'egad_genomes.json'}")
    if short:
        print("shortfall (complexity cell: from hardest row / taken): "
              + ", ".join(f"{c}: {v['row0']}/{v['taken']}" for c, v in short.items()))
    return 0


def _write_obj(obj, path) -> None:
    """``egad`` (``extra["surface"] == "mesh"``): the object's mesh as one
    group. Otherwise the parts as OBJ groups ``part_k``. Object frame,
    metres, 1-based indices, floats by ``repr`` (read back exactly). Mode
    ``x``: never overwrites."""
    import numpy as np

    if obj.extra.get("surface") == "mesh":
        lines = [f"# {obj.name} ({obj.source}); metres, origin at the centre of mass; one watertight mesh", "o mesh"]
        lines.extend(f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(obj.vertices, np.float64).tolist())
        lines.extend(f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(obj.faces, np.int64).tolist())
        with open(path, "x") as fh:
            fh.write("\n".join(lines) + "\n")
        return
    lines = [f"# {obj.name} ({obj.source}); metres, origin at the centre of mass; one group per convex part"]
    base = 1
    for k, (v, f) in enumerate(obj.parts):
        lines.append(f"o part_{k}")
        lines.extend(f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist())
        lines.extend(f"f {a + base} {b + base} {c + base}" for a, b, c in f.tolist())
        base += len(v)
    with open(path, "x") as fh:
        fh.write("\n".join(lines) + "\n")
