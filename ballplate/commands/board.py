"""``ballplate board SPEC --out FILE.png``: a printable calibration board at true scale."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("board", parents=[common], help="render a printable calibration board (PNG)")
    p.add_argument("spec", metavar="SPEC",
                   help="chessboard:COLSxROWS:SQUARE_MM or charuco:SQUARESXxSQUARESY:SQUARE_MM:MARKER_MM:DICT")
    p.add_argument("--out", required=True, metavar="FILE.png",
                   help="the PNG to write (its DPI is stored; print at 100 %%)")
    p.add_argument("--dpi", type=float, default=300.0, help="printer resolution (default 300)")
    p.add_argument("--margin-mm", type=float, default=10.0, help="white border (default 10 mm)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ballplate.calibration.boards import BoardSpec, write_board_png

    spec = BoardSpec.parse(args.spec)
    info = write_board_png(spec, args.out, args.dpi, args.margin_mm)
    print(f"wrote {info['path']}: {info['width_px']}x{info['height_px']} px at {info['dpi']:g} dpi = "
          f"{info['width_mm']:.1f} x {info['height_mm']:.1f} mm; square {spec.square_mm:g} mm = "
          f"{info['square_px']:.2f} px. Print at 100% (no 'fit to page') and measure a square.")
    return 0
