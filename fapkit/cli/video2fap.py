"""``fapkit video2fap IN -o OUT.fap``: FAPs from a video of a face wearing green markers
(the paper's section 3)."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser(
        "video2fap", help="estimate FAPs from a video of a face with green markers",
        description="Track the green markers of a video (MP4/AVI/... or a folder of PNG frames) and "
                    "estimate the head pose and the mouth FAPs with the linear iterative estimator of "
                    "Eisert, Chaudhuri & Girod (section 3). Writes the FAPs (the chosen FAPs plus head "
                    "pitch/yaw/roll 48-50 in AU) and a side CSV with the head translation (mm), the "
                    "iterations, the residuals and the lost markers of each frame. With a calibration "
                    "file that holds the head-at-rest pose (R, t), rotation and translation are relative "
                    "to it; with intrinsics only, to the head facing the camera at the distance found in "
                    "the first frame.")
    p.add_argument("input", metavar="IN", help="video file or folder of PNG frames")
    p.add_argument("-o", "--output", required=True, metavar="OUT.fap", help="FAP file to write (.fap or .fba)")
    p.add_argument("--camera", metavar="fx,fy,cx,cy|FILE.json",
                   help="camera intrinsics in pixels, or a calibration JSON (fx, fy, cx, cy and optionally "
                        "the head-at-rest pose R, t); default: 25 degree field of view, pose found in "
                        "the first frame")
    p.add_argument("--markers", metavar="FILE.json", help="marker layout (default: the generic head's 22 markers)")
    p.add_argument("--faps", metavar="LIST", default="3,6,7,12,13",
                   help="FAPs to estimate besides the head pose, numbers or names (default: 3,6,7,12,13)")
    p.add_argument("--fps", type=float, help="frame rate of the output (default: the video's)")
    p.add_argument("--side", metavar="FILE.csv", help="side file (default: OUT with .track.csv)")
    p.add_argument("--debug-video", metavar="OUT.mp4",
                   help="also write the video with detected (white) and re-projected (red) markers")
    g = p.add_argument_group("marker detection (eq. 1)")
    g.add_argument("--t1", type=float, help="green chromaticity threshold g/(r+g+b) (default: from frame 1)")
    g.add_argument("--t2", type=float, help="brightness threshold r+g+b, 0..765 (default: from frame 1)")
    g.add_argument("--window", type=int, default=10, help="half size of the search window, pixels (default 10)")
    g.add_argument("--min-pixels", type=int, default=5, help="smallest marker region, pixels (default 5)")
    g = p.add_argument_group("estimator")
    g.add_argument("--tolerance", type=float, default=1e-3,
                   help="stop when every change is below this fraction of its range (default 0.001)")
    g.add_argument("--linear", action="store_true",
                   help="use the head's linear basis at the neutral face (eq. 5) instead of sampled deformations")
    g.add_argument("--no-predict", action="store_true",
                   help="start each frame from the previous estimate (the paper) rather than from the "
                        "constant-velocity prediction")
    g.add_argument("--exact", action="store_true",
                   help="motion compensation with the head's own deformation at every iteration (slower)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import io as fio
    from ..video import markers as mk
    from ..video import parse_faps
    from ..video.tracking import estimate_video

    faps = parse_faps(args.faps)
    layout = None
    head = None
    if args.markers:
        from ..face import generic_head
        head = generic_head()
        layout = mk.read_layout(args.markers, head)
    seq, diag = estimate_video(args.input, args.camera, fps=args.fps, head=head, layout=layout, faps=faps,
                               t1=args.t1, t2=args.t2, window=args.window, min_pixels=args.min_pixels,
                               tolerance=args.tolerance, linear=args.linear, exact=args.exact,
                               predict=not args.no_predict,
                               progress=not args.quiet,
                               keep_results=False)
    seq.name = Path(args.input).stem
    fio.write(seq, args.output)
    side = args.side or str(Path(args.output).with_suffix(".track.csv"))
    diag.write_csv(side)
    if args.debug_video:
        write_debug_video(args.input, diag, args.debug_video)
    if not args.quiet:
        s = diag.summary()
        print(f"{args.input} -> {args.output}: {s['frames']} frames, {s['mean_iterations']:.2f} iterations "
              f"per frame (max {s['max_iterations']}), residual {s['mean_residual_px']:.2f} px, "
              f"{s['frames_with_lost_markers']} frames with lost markers; side file {side}")
    return 0


def write_debug_video(source, diag, path) -> None:
    """Re-read ``source`` and write it with the detected and re-projected markers drawn."""
    from ..video import io as vio
    frames, meta = vio.open_frames(source)
    writer = None
    try:
        for i, img in enumerate(frames):
            if i >= len(diag.iterations):
                break
            out = vio.draw_markers(img, diag.detected[i], diag.projected[i], diag.status[i])
            if writer is None:
                h, w = out.shape[:2]
                writer = vio.VideoWriter(path, diag.fps, w + (w % 2), h + (h % 2))
            if out.shape[0] % 2 or out.shape[1] % 2:  # H.264 wants even sizes
                import numpy as np
                out = np.pad(out, ((0, out.shape[0] % 2), (0, out.shape[1] % 2), (0, 0)))
            writer.write(out)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        writer.close()
