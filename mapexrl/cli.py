"""Command line: ``python -m mapexrl <command>``.

Commands:
    maps        list the maps found in the data folder and the fixed split
    draw        draw maps to PNG
    generate    write generated floor plans in MapEx format
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import maps
from .config import REPO_ROOT, resolve_data_dir


def _cmd_maps(args) -> int:
    root = resolve_data_dir(args.data)
    found = maps.available_maps(root)
    print(f"data folder: {root} ({len(found)} maps)")
    if not found:
        print(maps._missing_maps_message(root), file=sys.stderr)
        return 1
    split = {i: s for s in ("train", "test") for i in maps.split_ids(s)}
    for map_id in found:
        m = maps.load_map(map_id, root)
        print(f"  {map_id:16s} {split.get(map_id, '-'):5s} {m.paper_name or '':6s} "
              f"{m.size_m[0]:5.1f} x {m.size_m[1]:5.1f} m  {int(m.valid_space.max()):3d} rooms")
    return 0


def _cmd_draw(args) -> int:
    from . import viz
    ms = maps.load_maps(args.maps if args.maps in ("train", "test", "all", "*") else
                        args.maps.split(","), args.data)
    out = viz.draw_maps(ms, args.out)
    print(f"wrote {out}")
    return 0


def _cmd_generate(args) -> int:
    from .generator import generate_dataset
    folders = generate_dataset(args.out, args.n, seed=args.seed)
    print(f"wrote {len(folders)} floor plans to {args.out}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("maps", help="list maps and the split")
    p.add_argument("--data", help="folder of maps in MapEx format")
    p.set_defaults(fn=_cmd_maps)
    p = sub.add_parser("draw", help="draw maps to a PNG")
    p.add_argument("--maps", default="test", help="train, test, all, * or comma-separated ids")
    p.add_argument("--data", help="folder of maps in MapEx format")
    p.add_argument("--out", default=str(REPO_ROOT / "figures" / "maps.png"))
    p.set_defaults(fn=_cmd_draw)
    p = sub.add_parser("generate", help="write generated floor plans (MapEx format)")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("-n", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=_cmd_generate)
    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except (maps.MapFormatError, maps.MapsNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
