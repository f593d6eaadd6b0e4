"""The robot track's FMU slaves: one self-contained file per FMU (standard library only at run time).

Each file holds the physics as plain functions, used both by the slave's ``do_step`` and by the
analysis code, and one pythonfmu ``Fmi2Slave`` class. ``robotrack build`` packs each file into an
FMI 2.0 co-simulation FMU (``orchestrator.builder.build``).

Each file is self-contained on purpose: inside an FMU it is the only module of ours, under a
name that carries a digest of its source (so that versions never collide in one interpreter).
That is why small helpers such as ``check_parameter`` are repeated in every file rather than
shared: a shared module would need a unique name per version and would couple the FMUs.
"""

from pathlib import Path

FMU_DIR = Path(__file__).resolve().parent

#: model identifier -> slave source file, for the three components of the robot track
SOURCES = {
    "TrackPlant": FMU_DIR / "track_plant.py",
    "ServoChain": FMU_DIR / "servo_chain.py",
    "TrajectoryGenerator": FMU_DIR / "trajectory_generator.py",
}

#: every model that ``robotrack build`` writes: the three above and the alternative plants
MODELS = {**SOURCES, "CompliantTrackPlant": FMU_DIR / "compliant_track_plant.py"}
