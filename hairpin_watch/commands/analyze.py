"""``hairpin-watch analyze SCAN [--json] [--wire WxHrR | --design FILE]``: a scan's design
elements (paper Fig. 3 classes) and the section of its bends as bent."""

from __future__ import annotations

import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze",
        help="measure a scanned hairpin: its design elements",
        description="Read a scan (STL/PLY/OBJ mesh or PLY/PCD/XYZ/ASC point cloud, mm), find the "
        "wire's centerline and print the design elements: straights S, bends B_h/B_w "
        "(small/large radius, angle class, reverse bends R) and torsions T, with each bend's "
        "section as bent (inner and outer width, keystone ratio). A scan from one side (the "
        "face on the table never seen) needs the nominal wire: --wire or --design.",
    )
    p.add_argument("scan", help="scan file (STL, PLY, OBJ, PCD, XYZ, ASC) in millimetres")
    p.add_argument(
        "--json",
        action="store_true",
        help="print the analysis as JSON (file, seconds, wire, centerline_mm, elements, ...)",
    )
    p.add_argument("--reverse", action="store_true", help="traverse the part from the other end")
    nominal = p.add_mutually_exclusive_group()
    nominal.add_argument(
        "--wire",
        metavar="WxHrR",
        help="the nominal conductor, e.g. 4.5x2.36r0.7 (coating 0.1 mm on top; "
        "4.5x2.36r0.7c0.12 for another)",
    )
    nominal.add_argument(
        "--design", metavar="FILE", help="take the nominal wire from this design file (JSON)"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from geometry.analyze import analyze_file
    from geometry.classify import element_table
    from geometry.errors import NominalWireNeeded
    from hairpin_watch.design import load_design, wire_from_spec

    wire = None
    if args.wire:
        wire = wire_from_spec(args.wire)
    elif args.design:
        wire = load_design(args.design).wire
    try:
        result = analyze_file(args.scan, reverse=args.reverse, wire=wire).to_dict()
    except NominalWireNeeded as exc:
        raise NominalWireNeeded(f"{exc}: give it with --wire WxHrR or --design FILE") from None
    print(json.dumps(result) if args.json else element_table(result))
    return 0
