"""Benchmark: calibration accuracy against the virtual rig's truth, and its run time.

Renders (or opens) a SIMULATED archive, solves the calibration with each world
frame method and prints, per camera, the error against the true as-built rig
next to the baseline of using the nominal design rig uncalibrated, with the
ratio calibrated / baseline. Also the colour ΔE2000 and the solve time.

    .venv/bin/python bench/calibrate.py --preset eighth
    .venv/bin/python bench/calibrate.py --archive /tmp/scan
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from processing.archive.reader import open_archive
from processing.archive.truth import truth_dir_for
from processing.calibration.evaluation import camera_error
from processing.calibration.rig_match import calibrated_rig
from processing.calibration.solve import CalibrationOptions, build_file, solve_calibration
from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan
from processing.virtual_rig.rig_file import load_rig


def main() -> None:
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="sixteenth")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--archive", type=Path, default=None)
    args = parser.parse_args()
    if args.archive is None:
        args.archive = Path(tempfile.mkdtemp(prefix="calbench")) / "scan"
        t = time.perf_counter()
        simulate_scan(
            SimulationRequest(
                out=args.archive,
                preset=args.preset,
                painting="flat",
                tiles=(1, 1),
                seed=args.seed,
                contact_sheet=False,
            )
        )
        print(f"simulated {args.archive} ({args.preset}) in {time.perf_counter() - t:.1f} s")
    archive = open_archive(args.archive)
    true = load_rig(truth_dir_for(args.archive) / "rig_true.toml")
    nominal = archive.nominal_rig()
    print(
        "camera  method      focal %  pp px  rot deg  centre mm  plane px  "
        "(baseline: nominal design rig plane px, ratio)"
    )
    for method in ("chart", "flat_view", "nominal"):
        t = time.perf_counter()
        sol = solve_calibration(archive, CalibrationOptions(world_frame=method))
        dt = time.perf_counter() - t
        doc = build_file(sol, {k: "0" * 64 for k in sol.flats})
        rig = calibrated_rig(doc, nominal)
        for cam in ("left", "right", "gloss"):
            e = camera_error(rig.camera(cam), true.camera(cam))
            base = camera_error(nominal.camera(cam), true.camera(cam))
            print(
                f"{cam:7s} {method:10s} {e.focal_pct:+7.3f} {e.principal_point_px:6.2f} "
                f"{e.rotation_deg:8.3f} {e.centre_mm:10.2f} {e.plane_projection_px:9.3f}  "
                f"({base.plane_projection_px:8.2f}, "
                f"{e.plane_projection_px / base.plane_projection_px:.4f})"
            )
        print(
            f"        {method}: solve {dt:.1f} s, RMS "
            + ", ".join(f"{c.name} {c.reprojection_rms_px:.3f} px" for c in doc.cameras)
            + (
                f", chart {doc.chart_reprojection_rms_px:.3f} px"
                if doc.chart_reprojection_rms_px
                else ""
            )
        )
        for ce in doc.color:
            print(
                f"        colour {ce.camera}: ΔE2000 mean {ce.mean_delta_e2000:.3f}, "
                f"max {ce.max_delta_e2000:.3f} "
                f"({max(ce.delta_e2000, key=ce.delta_e2000.__getitem__)})"
            )


if __name__ == "__main__":
    main()
