"""Setting up a scan's journal and archive: new, or reopened for ``--resume``.

Also the firmware limits and the config digest a resume must match.
"""

from __future__ import annotations

import hashlib
import shutil

from edge.config import ScanConfig
from edge.journal import Journal, JournalError
from edge.plan.scan_plan import ScanPlan
from edge.plan.tile_program import bracket_of
from edge.scan.errors import ScanSetupError
from edge.scan.jsonlog import ScanLog
from processing.archive.digest import path_digest
from processing.archive.errors import ArchiveError
from processing.archive.manifest_builder import build_manifest
from processing.archive.models import (
    CalibrationRef,
    FrameMeta,
    Manifest,
    Painting,
    PatternSetRef,
)
from processing.archive.writer import MANIFEST_NAME, ArchiveWriter
from processing.virtual_rig.rig import perturbed_rig
from processing.virtual_rig.rig_file import rig_to_dict

JOURNAL_NAME = "journal.sqlite"
LOG_NAME = "logs/scan.jsonl"
DOSE_NAME = "logs/dose.json"


def config_digest(cfg: ScanConfig) -> str:
    """Digest of what defines the scan's tiles and frames (resume refuses a changed one)."""
    # The camera kind decides the frames' ``simulated`` flag, so it is part of the plan.
    part = cfg.model_dump_json(
        include={
            "rig": True,
            "painting": True,
            "overlap": True,
            "capture": True,
            "cameras": {"kind"},
        }
    )
    return hashlib.sha256(part.encode()).hexdigest()


def limits_ms(plan: ScanPlan, speed: float) -> dict[str, int]:
    """Firmware maximum on-times (CFG): generous bounds on one step's lights."""
    c = plan.config.capture
    slack = 5000 * max(1.0, speed)  # host time is multiplied by the emulator's speed
    fringe_stage = plan.estimate.light_on_s["PROJ"] * 1000
    return {
        "LED_MAX": int(min(600_000, c.gloss_s * 1000 * 2 + slack)),
        "PROJ_MAX": int(min(600_000, fringe_stage * 3 + slack)),
        "SHUT_MAX": int(
            min(600_000, max(c.longest_fringe_s, c.color_s, c.gloss_s) * 1000 * 2 + slack)
        ),
    }


def frame_metas(plan: ScanPlan) -> dict[str, FrameMeta]:
    bits = plan.rig.sensor.bits  # the cameras' code width: 14 for a D800E, 16 when binned
    return {
        s.name: FrameMeta.from_spec(s, simulated=plan.config.simulated, bits=bits)
        for s in plan.routine
    }


def open_archive_for(
    plan: ScanPlan, *, resume: bool, log: ScanLog | None = None
) -> tuple[Journal, ArchiveWriter]:
    """Create (or reopen, for ``--resume``) the journal and the archive of ``plan``.

    Raises
    ------
    ScanSetupError
        A new scan in a folder that holds one, a resume without a journal or with a
        changed config, or free disk below the estimate.
    """
    cfg = plan.config
    folder = cfg.output.folder
    jpath = folder / JOURNAL_NAME
    digest = config_digest(cfg)
    if not resume:
        if jpath.exists() or (folder / MANIFEST_NAME).exists():
            raise ScanSetupError(
                f"{folder}: already holds a scan; continue it with --resume or choose another "
                "output.folder"
            )
        folder.mkdir(parents=True, exist_ok=True)
        need = plan.estimate.total_bytes
    else:
        if not jpath.exists():
            raise ScanSetupError(f"{jpath}: no journal to resume (start without --resume)")
        need = 0
    free = shutil.disk_usage(folder).free
    journal = Journal(jpath)
    try:
        if resume:
            if journal.get("config_digest") != digest:
                raise ScanSetupError(
                    f"{cfg.output.folder}: the config's rig, painting, overlap or capture "
                    "changed since this scan started; resume with the original config"
                )
            left = sum(t.state != "done" for t in journal.tiles())
            need = left * plan.estimate.tile_bytes
        if free < need:
            raise ScanSetupError(
                f"{folder}: {free / 1e9:.2f} GB free, the scan needs about {need / 1e9:.2f} GB"
            )
        scan_id = journal.get("scan_id")
        if scan_id is None:
            scan_id = hashlib.sha256(f"{digest}{folder.resolve()}".encode()).hexdigest()[:32]
            journal.initialise(
                scan_id=scan_id, config_digest=digest, tiles=[t.tile_id for t in plan.grid.tiles]
            )
        if (folder / MANIFEST_NAME).exists():
            writer = ArchiveWriter.open(folder)
        else:
            writer = ArchiveWriter.create(
                folder, _build_manifest(plan, scan_id, calibration=_simulated_calibration(plan))
            )
    except (JournalError, ArchiveError) as exc:
        journal.close()
        raise ScanSetupError(str(exc)) from None
    except BaseException:
        journal.close()
        raise
    # A tile written just before a crash, but not yet journaled done, is done.
    for row in journal.tiles():
        if row.state != "done" and writer.tile_done(row.tile_id, verify_checksums=True):
            journal.mark_done(row.tile_id, reconciled=True)
            if log is not None:
                log.write("tile_reconciled", tile=row.tile_id)
    return journal, writer


def _simulated_calibration(plan: ScanPlan) -> CalibrationRef | None:
    """Render the SIMULATED calibration session when the config asks for one.

    Runs before the manifest exists, so a crash here leaves no archive: the
    folder is rendered afresh on the next start.
    """
    sim = plan.config.simulation
    if not plan.config.simulated or sim is None or not sim.calibration_frames:
        return None
    # Imported here: the renderer pulls in colour-science and OpenCV, which a real scan never needs.
    from processing.synthetic.simulate_scan import write_simulated_calibration

    folder = plan.config.output.folder / "calibration"
    if folder.exists():
        shutil.rmtree(folder)
    write_simulated_calibration(
        folder, perturbed_rig(plan.preset, sim.seed), seed=sim.seed, noise=sim.noise
    )
    return CalibrationRef(kind="frames", path="calibration", sha256=path_digest(folder))


def _build_manifest(
    plan: ScanPlan, scan_id: str, *, calibration: CalibrationRef | None = None
) -> Manifest:
    cfg = plan.config
    p = cfg.painting
    metas = frame_metas(plan)
    return build_manifest(
        painting=Painting(
            name=p.name,
            width_mm=p.width_mm,
            height_mm=p.height_mm,
            origin_x_mm=p.origin_x_mm,
            origin_y_mm=p.origin_y_mm,
        ),
        rig_geometry=rig_to_dict(plan.rig),
        rig_preset=plan.preset.name,
        grid=plan.grid,
        frames=[(metas[s.name], plan.shapes[s.name]) for s in plan.routine],
        patterns=PatternSetRef(
            name=cfg.capture.patterns,
            periods_px=plan.patterns.periods,
            steps=plan.patterns.steps,
            directions=plan.patterns.directions,
        ),
        polarizer_deg=cfg.capture.polarizer_deg,
        led_level=cfg.capture.led_level / 255.0,
        exposures_s={
            "fringe": cfg.capture.fringe_s,
            "color": cfg.capture.color_s,
            "gloss": cfg.capture.gloss_s,
        },
        simulated=cfg.simulated,
        scan_id=scan_id,
        calibration=calibration,
        fringe_exposure=cfg.capture.fringe_exposure,
        optional_frames={s.name for s in plan.routine if bracket_of(s) is not None},
    )
