"""Prepare the iCub URDF from `icub-models` for PyBullet, once, into a cache outside the repository.

Any `icub-models` model is prepared the same way (`ROBOT_NAME`, `iCubGazeboV2_7`, by default; `iCubGazeboV3` too).
The raw models cannot be loaded as-is (see DESIGN.md, "The robot"):

* 175 of V2_7's 214 links (16 of V3's 58) are sensor/skin/frame links without `<inertial>`; PyBullet gives each
  1 kg and V2_7 weighs 208 kg instead of 33.06 kg. They are stripped, with the fixed joints that hold them.
* Its collision meshes are STL files whose convex hulls have up to 2175 vertices. Each is replaced by the convex
  hull of `HULL_VERTICES` of its points chosen by farthest-point sampling (deterministic), written as OBJ.
* Visual meshes are dropped from the training model (kept, with resolved paths, in the rendering model).
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROBOT_NAME = "iCubGazeboV2_7"
HULL_VERTICES = 32  # per collision mesh; ~32 doubled the step rate in the probe with no loss of stability
PREPARATION_VERSION = "2"  # bump when the preparation changes, so caches are rebuilt


@dataclass(frozen=True)
class PreparedModel:
    """Paths of a prepared model."""

    train_urdf: Path  # collision hulls, no visuals
    render_urdf: Path  # collision hulls and the original visual meshes
    source_urdf: Path


def source_urdf_path(robot: str = ROBOT_NAME) -> Path:
    import icub_models

    try:
        return Path(icub_models.get_model_file(robot))
    except FileNotFoundError:
        names = ", ".join(sorted(icub_models.get_robot_names()))
        raise FileNotFoundError(f"icub-models has no model {robot!r}; it has: {names}") from None


def urdf_mass(path: Path) -> float:
    """Sum of the `<inertial>` masses of a URDF's links (kg): the robot's true mass."""
    root = ET.parse(path).getroot()
    return sum(float(link.find("inertial/mass").get("value")) for link in root.findall("link[inertial]"))


@dataclass(frozen=True)
class ForceTorqueSensor:
    """A six-axis F/T sensor of the source URDF: a fixed joint between two links with mass.

    `URDF_MERGE_FIXED_LINKS` merges `child` into `parent`, so PyBullet cannot read this joint's wrench directly.
    `xyz`/`rpy` place the sensor frame in the joint frame (which is the child link's frame); `joint_xyz`/`joint_rpy`
    place the joint frame in the parent link's frame; `parent_mass` (kg) and `parent_com` (m, parent frame) are the
    parent link's own inertial (`repro.envs.simulation` needs them to move a joint reaction onto the sensor).
    """

    name: str
    joint: str
    parent: str
    child: str
    frame: str  # "sensor", "child" or "parent": the frame the readings are expressed in
    direction: str  # "child_to_parent" or "parent_to_child": which wrench is measured
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    joint_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    joint_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    parent_mass: float = 0.0
    parent_com: tuple[float, float, float] = (0.0, 0.0, 0.0)


def force_torque_sensors(path: Path) -> tuple[ForceTorqueSensor, ...]:
    """The `<sensor type="force_torque">` elements of a source URDF (the prepared one strips their frames)."""
    root = ET.parse(path).getroot()
    joints = {joint.get("name"): joint for joint in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}

    def vector(element, key):
        return tuple(float(v) for v in (element.get(key, "0 0 0") if element is not None else "0 0 0").split())

    sensors = []
    for sensor in root.findall("sensor[@type='force_torque']"):
        joint = joints[sensor.find("parent").get("joint")]
        origin = sensor.find("origin")
        parent = joint.find("parent").get("link")
        inertial = links[parent].find("inertial")
        sensors.append(
            ForceTorqueSensor(
                name=sensor.get("name"),
                joint=joint.get("name"),
                parent=parent,
                child=joint.find("child").get("link"),
                frame=sensor.findtext("force_torque/frame", "child"),
                direction=sensor.findtext("force_torque/measure_direction", "child_to_parent"),
                xyz=vector(origin, "xyz"),
                rpy=vector(origin, "rpy"),
                joint_xyz=vector(joint.find("origin"), "xyz"),
                joint_rpy=vector(joint.find("origin"), "rpy"),
                parent_mass=float(inertial.find("mass").get("value")) if inertial is not None else 0.0,
                parent_com=vector(inertial.find("origin") if inertial is not None else None, "xyz"),
            )
        )
    return tuple(sensors)


def cache_root() -> Path:
    base = os.environ.get("REPRO_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME", "~/.cache"), "repro")
    return Path(base).expanduser()


def resolve_package_path(filename: str, share_dir: Path) -> Path:
    """Map `package://iCub/...` to the package's share folder."""
    prefix = "package://iCub/"
    if not filename.startswith(prefix):
        raise ValueError(f"unexpected mesh path {filename!r}: expected it to start with {prefix!r}")
    return share_dir / filename[len(prefix) :]


def read_stl_vertices(path: Path) -> np.ndarray:
    """Vertices (M, 3) of a binary or ASCII STL file, duplicates removed."""
    data = path.read_bytes()
    if data[:5].lower() == b"solid" and b"facet" in data[:1000]:
        values = [line.split()[1:4] for line in data.decode("ascii", "replace").splitlines() if "vertex" in line]
        vertices = np.asarray(values, dtype=np.float64)
    else:
        count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        triangles = np.frombuffer(data, dtype=record, count=count, offset=84)
        vertices = triangles["v"].reshape(-1, 3).astype(np.float64)
    return np.unique(vertices, axis=0)


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """Deterministic farthest-point sampling, starting from the point farthest from the centroid."""
    if len(points) <= count:
        return points
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
    distance = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def simplified_hull(vertices: np.ndarray, count: int = HULL_VERTICES) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of `count` well-spread points of `vertices`: (points, triangles)."""
    from scipy.spatial import ConvexHull

    hull_points = vertices[ConvexHull(vertices).vertices]
    points = farthest_points(hull_points, count)
    return points, ConvexHull(points).simplices


def write_obj(path: Path, points: np.ndarray, triangles: np.ndarray) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in points]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    path.write_text("\n".join(lines) + "\n")


def strip_massless_links(root: ET.Element) -> None:
    """Remove links without <inertial>, the joints that attach them, and gazebo tags that name them."""
    massless = {link.get("name") for link in root.findall("link") if link.find("inertial") is None}
    for link in root.findall("link"):
        if link.get("name") in massless:
            root.remove(link)
    for joint in root.findall("joint"):
        if joint.find("child").get("link") in massless or joint.find("parent").get("link") in massless:
            if joint.get("type") != "fixed":
                raise ValueError(f"joint {joint.get('name')} moves a massless link; the model changed")
            root.remove(joint)
    for element in list(root):
        if element.tag not in ("link", "joint"):
            root.remove(element)
    for axis in root.iter("axis"):  # some axes are not unit vectors; Bullet's inverse dynamics warns every call
        xyz = np.array([float(v) for v in axis.get("xyz").split()])
        axis.set("xyz", " ".join(f"{v:.12g}" for v in xyz / np.linalg.norm(xyz)))


def check_masses(root: ET.Element, true_mass: float, robot: str) -> None:
    """Every kept link has a positive mass and together they weigh the source URDF's true mass."""
    masses = {link.get("name"): link.find("inertial/mass") for link in root.findall("link")}
    massless = [name for name, mass in masses.items() if mass is None or float(mass.get("value")) <= 0]
    if massless:
        raise ValueError(f"{robot}: massless links left after stripping: {', '.join(massless)}")
    total = sum(float(mass.get("value")) for mass in masses.values())
    if abs(total - true_mass) > 1e-6 * true_mass:
        raise ValueError(f"{robot}: kept links weigh {total:.4f} kg, the URDF {true_mass:.4f} kg")


def prepare(cache: Path | None = None, robot: str = ROBOT_NAME) -> PreparedModel:
    """Build (or reuse) the cleaned training and rendering URDFs of `robot`. Safe to call from many processes."""
    source = source_urdf_path(robot)
    share_dir = source.parents[2]
    text = source.read_bytes()
    key = f"{PREPARATION_VERSION}|{HULL_VERTICES}|{share_dir}".encode()  # the render model points into share_dir
    digest = hashlib.sha256(text + key).hexdigest()[:12]
    folder = (cache or cache_root()) / f"{robot}-{digest}"  # one folder per model and source version
    model = PreparedModel(folder / "train.urdf", folder / "render.urdf", source)
    if model.train_urdf.exists() and model.render_urdf.exists():
        return model

    staging = folder.with_name(f"{folder.name}.tmp{os.getpid()}")
    (staging / "hulls").mkdir(parents=True, exist_ok=True)
    root = ET.fromstring(text)
    strip_massless_links(root)
    check_masses(root, urdf_mass(source), robot)
    for link in root.findall("link"):
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue
            stl = resolve_package_path(mesh.get("filename"), share_dir)
            points, triangles = simplified_hull(read_stl_vertices(stl))
            obj = staging / "hulls" / (stl.stem + ".obj")
            write_obj(obj, points, triangles)
            mesh.set("filename", str(folder / "hulls" / obj.name))
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is not None:
                mesh.set("filename", str(resolve_package_path(mesh.get("filename"), share_dir)))
    ET.ElementTree(root).write(staging / "render.urdf")
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    ET.ElementTree(root).write(staging / "train.urdf")
    try:
        staging.rename(folder)
    except OSError:  # another process finished first
        import shutil

        shutil.rmtree(staging, ignore_errors=True)
    return model
