"""Build the lab's MJCF in code from ``models/`` (arm, layout, labware, tools).

Frames: the MuJoCo world frame *is* the arm base frame of ``models/lab_layout.json`` (x forward
toward the grid, y left, z up, origin at the arm base on the table top, z = 0 is the table top).

Contact bits (MuJoCo collides a pair when ``contype_a & conaffinity_b`` or the reverse is set):
table and equipment 1/1; labware 2/(1|2|4); finger pads and suction cup 4/0 (they touch only
labware and the stir bar); stir bar 8/(1|4). The stir bar therefore passes through the vessels'
solid cylinders and comes to rest on whatever is below them, which makes "dropped into the
opening" end up *inside* the vessel; the arm and the tool housings collide with nothing.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from models import ARM_MJCF, TOOL_NAMES, load_labware, load_layout, load_tools
from services.sim import tags
from services.sim.placement import load_stir_bar
from services.sim.tools import ToolParts, build_tool

TIMESTEP_S = 0.002
TAG_PLATE_HALF_THICK_M = 0.001
SCALE_PLATE_HALF_THICK_M = 0.003
SCALE_PLATE_MASS_KG = 0.2
WRIST_BODY = "fr5_link6"


@dataclass(frozen=True)
class SceneModel:
    """The generated scene: MJCF text, its in-memory assets and the names the Lab drives."""

    xml: str
    assets: dict[str, bytes]
    objects: tuple[str, ...]
    vessels: tuple[str, ...]
    tools: dict[str, ToolParts]
    cameras: tuple[str, ...]


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo camera axes (x right, y up; the camera looks along -z) aiming from ``pos`` at ``target``."""
    f = target - pos
    f = f / np.linalg.norm(f)
    x = np.cross(f, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(-f, x)
    return x, y


def _layout_number(v: object) -> float:
    """A number from the layout's loosely typed sections; raises ValueError naming the value."""
    if not isinstance(v, int | float):
        raise ValueError(f"expected a number in models/lab_layout.json, got {v!r}")
    return float(v)


def _fmt(v: object) -> str:
    return " ".join(f"{float(a):.9g}" for a in np.ravel(np.asarray(v, dtype=float)))


def _arm_parts() -> tuple[str, str, str]:
    """The FR5's <default>, <worldbody> and <actuator> children, verbatim from models/fr5.xml."""
    root = ET.parse(ARM_MJCF).getroot()
    # A cobot's controller compensates its own links' gravity; without it the position servos
    # sag ~7 mrad at the shoulder. Tools and payloads stay uncompensated (their weight is a load).
    for body in root.iter("body"):
        body.set("gravcomp", "1")
    parts = []
    for tag in ("default", "worldbody", "actuator"):
        el = root.find(tag)
        if el is None:
            raise ValueError(f"{ARM_MJCF} has no <{tag}>")
        parts.append("".join(ET.tostring(c, encoding="unicode") for c in el))
    return parts[0], parts[1], parts[2]


def _table(layout_table: dict[str, object]) -> str:
    xr, yr = layout_table["x_range_m"], layout_table["y_range_m"]
    assert isinstance(xr, list) and isinstance(yr, list)
    th = _layout_number(layout_table["thickness_m"])
    c = ((xr[0] + xr[1]) / 2, (yr[0] + yr[1]) / 2, -th / 2)
    h = ((xr[1] - xr[0]) / 2, (yr[1] - yr[0]) / 2, th / 2)
    return (
        f'<geom name="table" type="box" size="{_fmt(h)}" pos="{_fmt(c)}" rgba="0.55 0.42 0.3 1"'
        ' contype="1" conaffinity="1"/>'
    )


def _grid() -> str:
    grid = load_layout().grid
    hx, hy = grid.cell_size_m[0] / 2 - 0.004, grid.cell_size_m[1] / 2 - 0.004
    out = []
    for i in range(12):
        x, y = grid.centre(f"G{i + 1}")
        shade = 0.82 if (i // 4 + i % 4) % 2 == 0 else 0.72
        out.append(
            f'<geom name="cell_G{i + 1}" type="box" size="{hx:.4f} {hy:.4f} 0.0005" pos="{x} {y} 0.0005"'
            f' rgba="{shade} {shade} {shade + 0.05:.2f} 1" contype="0" conaffinity="0"/>'
        )
        # Row marker: 1, 2 or 3 dots (near, middle, far row) in the cell's far corner.
        for k in range(i // 4 + 1):
            out.append(
                f'<geom type="cylinder" size="0.006 0.0006"'
                f' pos="{x + hx - 0.015:.4f} {y - hy + 0.015 + 0.016 * k:.4f} 0.0006"'
                ' rgba="0.2 0.2 0.2 1" contype="0" conaffinity="0"/>'
            )
    return "".join(out)


def _equipment() -> str:
    layout = load_layout()
    out = []
    for name, eq in layout.equipment.items():
        x, y = layout.grid.centre(eq.cell)
        sx, sy, sz = eq.size_m
        if eq.kind == "scale":
            hz = sz / 2 - SCALE_PLATE_HALF_THICK_M
            out.append(
                f'<body name="{name}" pos="{x} {y} 0">'
                f'<geom name="{name}_housing" type="box" size="{sx / 2} {sy / 2} {hz}" pos="0 0 {hz}"'
                ' rgba="0.25 0.25 0.28 1" contype="1" conaffinity="1"/>'
                f'<body name="{name}_plate" pos="0 0 {sz - SCALE_PLATE_HALF_THICK_M}">'
                f'<geom name="{name}_plate_geom" type="box"'
                f' size="{sx / 2 - 0.01} {sy / 2 - 0.01} {SCALE_PLATE_HALF_THICK_M}"'
                f' mass="{SCALE_PLATE_MASS_KG}" rgba="0.8 0.8 0.82 1" contype="1" conaffinity="1"/>'
                f'<site name="{name}_site" pos="0 0 0" size="0.005"/>'
                "</body></body>"
            )
        elif eq.kind == "hotplate_stirrer":
            out.append(
                f'<body name="{name}" pos="{x} {y} 0">'
                f'<geom name="{name}_housing" type="box" size="{sx / 2} {sy / 2} {sz / 2}" pos="0 0 {sz / 2}"'
                ' rgba="0.9 0.9 0.88 1" contype="1" conaffinity="1"/>'
                f'<geom name="{name}_top" type="cylinder" size="{min(sx, sy) / 2 - 0.01} 0.0008" pos="0 0 {sz + 0.0008}"'
                ' rgba="0.5 0.5 0.55 1" contype="0" conaffinity="0"/>'
                f'<geom name="{name}_knob" type="cylinder" size="0.012 0.008" pos="{sx / 2} 0 {sz / 3}" zaxis="1 0 0"'
                ' rgba="0.8 0.1 0.1 1" contype="0" conaffinity="0"/>'
                "</body>"
            )
        else:
            raise ValueError(f"unknown equipment kind {eq.kind!r} for {name!r}; kinds: scale, hotplate_stirrer")
    return "".join(out)


RACK_LOOK = 'rgba="0.4 0.4 0.42 1" contype="0" conaffinity="0"'


def _rack() -> str:
    layout = load_layout()
    out = []
    for tool in TOOL_NAMES:
        x, y, z = layout.rack_slot(tool)
        out.append(
            f'<geom type="box" size="0.055 0.008 0.004" pos="{x} {y - 0.048} {z + 0.004}" {RACK_LOOK}/>'
            f'<geom type="box" size="0.055 0.008 0.004" pos="{x} {y + 0.048} {z + 0.004}" {RACK_LOOK}/>'
            f'<geom type="cylinder" size="0.008 {z / 2}" pos="{x} {y + 0.048} {z / 2}" {RACK_LOOK}/>'
        )
    return "".join(out)


def _tools() -> tuple[str, str, dict[str, ToolParts]]:
    layout, tools = load_layout(), load_tools()
    bodies, acts = [], []
    parts: dict[str, ToolParts] = {}
    for name in TOOL_NAMES:
        p = build_tool(name, tools.tools[name])
        parts[name] = p
        x, y, z = layout.rack_slot(name)
        # On the rack a tool hangs with +z down, the way the flange docks onto it from above.
        bodies.append(f'<body name="tool_{name}" pos="{x} {y} {z}" quat="0 1 0 0"><freejoint name="tool_{name}_free"/>')
        bodies.append(p.body_xml)
        bodies.append(f'<site name="{name}_tcp" pos="0 0 {tools.tools[name].flange_to_tcp_m}" size="0.006" rgba="0 1 0 1"/>')
        bodies.append("</body>")
        acts.append(p.actuator_xml)
    return "".join(bodies), "".join(acts), parts


def _labware(assets: dict[str, bytes]) -> tuple[str, str, tuple[str, ...], tuple[str, ...]]:
    lw = load_labware()
    assets["blank.png"] = tags.blank_png()
    bodies, mats, objects, vessels = [], [], [], []
    for k, (obj, tag_id) in enumerate(lw.instances.items()):
        kind = lw.kind_of(obj)
        spec = lw.kinds[kind]
        assets[f"tag{tag_id}.png"] = tags.tag_png(tag_id)
        mats.append(
            f'<texture name="tex_{obj}" type="cube" filefront="tag{tag_id}.png" fileback="blank.png"'
            ' fileleft="blank.png" fileright="blank.png" fileup="blank.png" filedown="blank.png"/>'
            f'<material name="mat_{obj}" texture="tex_{obj}" specular="0" shininess="0"/>'
        )
        half = tags.plate_side_m(spec.tag_side_m) / 2
        # Parked far below the table; reset() places every object.
        bodies.append(f'<body name="{obj}" pos="{0.05 * k} 0 -1"><freejoint name="{obj}_free"/>')
        if spec.primitive == "cylinder":
            rgba = {
                "beaker": "0.75 0.88 0.95 0.8",
                "flask": "0.85 0.8 0.95 0.8",
                "tube": "0.9 0.95 0.8 0.85",
                "bottle": "0.55 0.35 0.2 1",
            }.get(kind, "0.8 0.8 0.8 0.8")
            bodies.append(
                f'<geom name="{obj}_geom" type="cylinder" size="{spec.radius_m} {spec.height_m / 2}"'
                f' mass="{spec.mass_empty_kg}" rgba="{rgba}" contype="2" conaffinity="7" friction="0.9 0.01 0.001"/>'
            )
            face_x = spec.radius_m
            vessels.append(obj)
        else:
            bodies.append(
                f'<geom name="{obj}_geom" type="box" size="{_fmt(np.asarray(spec.size_m) / 2)}"'
                f' mass="{spec.mass_empty_kg}" rgba="0.35 0.45 0.6 1" contype="2" conaffinity="7"/>'
            )
            face_x = spec.size_m[0] / 2
        # Plate frame: x = object +y, y = object +z, z = object +x (outward), so the texture's "front"
        # face (+z of the box) reads upright to a viewer facing the object's +x side.
        bodies.append(
            f'<geom name="{obj}_tag" type="box" size="{half:.6f} {half:.6f} {TAG_PLATE_HALF_THICK_M}"'
            f' pos="{face_x + TAG_PLATE_HALF_THICK_M:.6f} 0 {spec.tag_z_m}" xyaxes="0 1 0 0 0 1"'
            f' material="mat_{obj}" contype="0" conaffinity="0" mass="0"/>'
        )
        bodies.append("</body>")
        objects.append(obj)
    return "".join(bodies), "".join(mats), tuple(objects), tuple(vessels)


def _cameras() -> tuple[str, tuple[str, ...]]:
    cams = load_layout().cameras
    fovy = _layout_number(cams["fovy_deg"])
    out, names = [], []
    for name in ("cam1", "cam2"):
        c = cams[name]
        assert isinstance(c, dict)
        pos, target = np.asarray(c["position_m"], float), np.asarray(c["look_at_m"], float)
        x, y = look_at_xyaxes(pos, target)
        out.append(f'<camera name="{name}" pos="{_fmt(pos)}" xyaxes="{_fmt(x)} {_fmt(y)}" fovy="{fovy}"/>')
        names.append(name)
    return "".join(out), tuple(names)


WELD_SOLREF = "0.005 1"
INTEGRATOR = "implicit"
"""Not ``implicitfast``: it drops the Coriolis terms' derivatives, and a held vessel turned about a
horizontal axis faster than ~15 deg/s (the pour about the lip) then shakes its weld apart within
20 ms (80 N from 0.1 N). ``implicit`` holds at 40 deg/s (0.3 N) for 15 % fewer steps per second."""
"""Weld stiffness: MuJoCo's default (0.02 s) lets a 0.6 kg tool sag ~5 mm off the flange; 0.005 s
(2.5 physics steps) keeps it to ~0.5 mm and was stable in every test (2 x timestep is the floor)."""


def _welds(objects: tuple[str, ...], vessels: tuple[str, ...]) -> str:
    """Run-time toggled welds; the Lab writes each relpose into eq_data before activating it."""
    out = []
    for tool in TOOL_NAMES:
        out.append(
            f'<weld name="couple_{tool}" body1="{WRIST_BODY}" body2="tool_{tool}" active="false" relpose="0 0 0.1 1 0 0 0"/>'
        )
        out.append(f'<weld name="rack_{tool}" body1="world" body2="tool_{tool}" active="false" relpose="0 0 0 1 0 0 0"/>')
    for obj in (*objects, "stir_bar"):
        out.append(f'<weld name="grasp_{obj}" body1="{WRIST_BODY}" body2="{obj}" active="false" relpose="0 0 0 1 0 0 0"/>')
    for v in vessels:
        out.append(f'<weld name="bar_in_{v}" body1="{v}" body2="stir_bar" active="false" relpose="0 0 0 1 0 0 0"/>')
    return "".join(out).replace('active="false"', f'active="false" solref="{WELD_SOLREF}"')


def build_scene() -> SceneModel:
    """The whole lab as MJCF. Objects are parked below the table; ``Lab.reset`` places them."""
    layout = load_layout()
    cams = layout.cameras
    width, height = int(_layout_number(cams["width_px"])), int(_layout_number(cams["height_px"]))
    assets: dict[str, bytes] = {}
    arm_default, arm_body, arm_act = _arm_parts()
    tool_bodies, tool_acts, tool_parts = _tools()
    lab_bodies, mats, objects, vessels = _labware(assets)
    cam_xml, cam_names = _cameras()
    bar = load_stir_bar()
    xml = f"""<mujoco model="autochem_lab">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP_S}" integrator="{INTEGRATOR}"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <quality offsamples="0" shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>
  <default>{arm_default}</default>
  <asset>{mats}</asset>
  <worldbody>
    <light name="sun" pos="0.4 0 2.0" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    {_table(layout.table)}{_grid()}{_equipment()}{_rack()}{cam_xml}
    {arm_body}
    {tool_bodies}
    {lab_bodies}
    <body name="stir_bar" pos="0 0 -1.5"><freejoint name="stir_bar_free"/>
      <geom name="stir_bar_geom" type="capsule" size="{bar.radius_m} {bar.half_length_m}" zaxis="1 0 0"
        mass="{bar.mass_kg}" rgba="0.95 0.95 0.95 1" contype="8" conaffinity="5"/>
    </body>
  </worldbody>
  <equality>{_welds(objects, vessels)}</equality>
  <actuator>{arm_act}{tool_acts}</actuator>
  <sensor><force name="scale_force" site="scale_site"/></sensor>
</mujoco>
"""
    return SceneModel(xml, assets, objects, vessels, tool_parts, cam_names)


def quat_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about world z."""
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
