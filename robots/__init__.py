"""Robot models, generated from one parameter file per robot (``robots/<name>/params.yaml``).

- :func:`robot_spec` reads the parameter file (:class:`robots.params.RobotSpec`);
- :func:`robot_info` is the light description the scenario loader validates names against;
- :func:`build_robot_files` writes ``<out>/<name>.urdf`` and ``<out>/<name>.xml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from robots.errors import ModelError, unknown_name_message

if TYPE_CHECKING:                      # robots.params (numpy, PyYAML) is imported when a robot is first read
    from robots.params import FootSpec, RobotSpec

ROBOTS_DIR = Path(__file__).resolve().parent

#: Standard gravity [m/s^2], the value Pinocchio uses by default; the MJCF writes it and every module of
#: ``pipeline`` takes it from here (as ``pipeline.GRAVITY``).
GRAVITY = 9.81


def robot_names() -> tuple[str, ...]:
    """Robots that have a parameter file."""
    return tuple(sorted(p.parent.name for p in ROBOTS_DIR.glob("*/params.yaml")))


@lru_cache(maxsize=None)
def robot_spec(name: str) -> RobotSpec:
    """The parsed parameter file of robot ``name`` (cached)."""
    if name not in robot_names():
        raise ModelError(unknown_name_message("robot", name, robot_names()))
    from robots.params import load_spec

    return load_spec(ROBOTS_DIR / name / "params.yaml")


@dataclass(frozen=True)
class SurfaceInfo:
    """A contact surface of the robot."""

    name: str
    link: str
    kind: str                    # "planar" or "point"
    points: tuple[str, ...]      # frame names of the contact points


@dataclass(frozen=True)
class RobotInfo:
    """Names a scenario may refer to, and the parts generic code refers to by role."""

    name: str
    joint_names: tuple[str, ...]             # actuated joints, Stack-of-Tasks order
    surfaces: dict[str, SurfaceInfo]
    collision_bodies: tuple[str, ...]
    adjacent_pairs: frozenset[frozenset[str]]  # never checked for self-collision
    half_sitting: dict[str, float]           # joint -> [rad]
    frames: tuple[str, ...]                  # every named frame (surfaces, points, extra frames)
    root_link: str = ""                      # the floating base link
    feet: tuple[FootSpec, ...] = ()          # right, left: sole surface, ankle frame, knee joint
    seat_surfaces: tuple[str, ...] = ()      # surfaces a seated robot rests on

    @property
    def knee_joints(self) -> tuple[str, ...]:
        """The knee joints, right then left (the paper's Fig. 6 plots their torques)."""
        return tuple(f.knee for f in self.feet)


@lru_cache(maxsize=None)
def robot_info(name: str) -> RobotInfo:
    """Light description of robot ``name`` (no Pinocchio, no MuJoCo)."""
    spec = robot_spec(name)
    surfaces = {s.name: SurfaceInfo(s.name, s.link, s.kind, tuple(p.name for p in s.points)) for s in spec.surfaces}
    bodies = tuple(dict.fromkeys(c.body for c in spec.capsules))
    frames = tuple(dict.fromkeys([s.name for s in spec.surfaces] + [p.name for s in spec.surfaces for p in s.points]
                                 + [f.name for f in spec.frames]))
    return RobotInfo(name=spec.name, joint_names=spec.joint_names, surfaces=surfaces, collision_bodies=bodies,
                     adjacent_pairs=spec.adjacent, half_sitting=dict(spec.half_sitting), frames=frames,
                     root_link=spec.root_link, feet=spec.feet, seat_surfaces=spec.seat_surfaces)


def build_robot_files(name: str, out_dir: Path, *, rigid_ankles: bool = False) -> list[Path]:
    """Write ``<out_dir>/<name>.urdf`` and ``<out_dir>/<name>.xml``; return their paths."""
    from robots.mjcf import mjcf_string
    from robots.urdf import urdf_string

    spec = robot_spec(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    urdf = out_dir / f"{name}.urdf"
    xml = out_dir / f"{name}.xml"
    urdf.write_text(urdf_string(spec))
    xml.write_text(mjcf_string(spec, rigid_ankles=rigid_ankles))
    return [urdf, xml]
