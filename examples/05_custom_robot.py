"""Describe your own arm in TOML (or in code) and use it like a bundled robot.

Run from the repo root:  python examples/05_custom_robot.py
"""

import tempfile
from pathlib import Path

import numpy as np

import ccik

ROBOT_TOML = """
name = "my_arm"
description = "two pneumatic sections, lengths in millimetres, pressures in bar"
length_unit = "mm"
pressure_unit = "bar"
angle_unit = "deg"

[[section]]
name = "proximal"
rest_length = 200
radius = 25
offset = 0
length_limits = [200, 260]
length_rate_limit = 50          # mm/s
[section.actuator]
model = "polynomial"            # l = L0 + c1·p + c2·p² (p in bar, l in mm), monotone on the limits
coefficients = [12.0, -0.4]
pressure_limits = [0, 6]
pressure_rate_limit = 10        # bar/s

[[section]]
name = "distal"
rest_length = 150
radius = 18
offset = 60                     # actuator 1 at 60° from the section's +x axis
length_limits = [150, 195]
[section.actuator]
model = "affine"                # l = L0 + gain·p
gain = 7.5                      # mm/bar
pressure_limits = [0, 6]
"""

with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "my_arm.toml"
    path.write_text(ROBOT_TOML)
    robot = ccik.load_robot(path)  # values are converted to SI on load

print(robot.name, "-", robot.description)
print("rest lengths [m]:", robot.rest_lengths)
print("length bounds from length and pressure limits [m]:\n", robot.feasible_length_bounds)

pressures_bar = np.array([3.0, 0.0, 1.0, 0.0, 4.0, 4.0])
q = robot.lengths_from_pressures(pressures_bar * 1e5)
model = ccik.make_model(robot, "allen")
print("tip position [m]:", np.round(model.fk(q)[:3, 3], 5))
print("pressures back from lengths [bar]:", np.round(robot.pressures_from_lengths(q) / 1e5, 6))

# The same kind of arm built in code, e.g. for a parameter study:
arm = ccik.Robot(sections=[
    ccik.Section(rest_length=0.04, radius=0.005, extensible=False, length_limits=(0.035, 0.045), n_disks=8),
    ccik.Section(rest_length=0.03, radius=0.004, extensible=False, length_limits=(0.026, 0.034), n_disks=6),
])
print("tendon arm tip at rest [m]:", ccik.make_model(arm, "jones").fk(arm.rest_lengths)[:3, 3])

# Malformed files fail with the file, the field and the problem:
with tempfile.TemporaryDirectory() as tmp:
    bad = Path(tmp) / "bad.toml"
    # a negative radius; a file that gives offsets without angle_unit (60 would silently be 60 rad)
    for text in (ROBOT_TOML.replace("radius = 25", "radius = -25"), ROBOT_TOML.replace('angle_unit = "deg"\n', "")):
        bad.write_text(text)
        try:
            ccik.load_robot(bad)
        except ccik.RobotFileError as exc:
            print("RobotFileError:", str(exc).replace(str(bad), "bad.toml"))
