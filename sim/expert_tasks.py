"""The expert's motion for each kitchen task, a table keyed by task.

The articulated tasks name a primitive of ``ScriptedExpert`` and where it acts: the site the
hand goes to, the body whose frame it moves in, and for a push the contact offset, the joint
goal it drives towards, where it stops, its rate and how far it leads the measured joint.
The joint itself is the task's own (``sim.tasks.TASKS[task].indices[0]``), never re-typed
here. The kettle and the hinge cabinet have motions of their own (a grasp and carry; a door
opened around its handle edge).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Motion:
    primitive: str  # a ScriptedExpert method, without its leading underscore
    params: dict[str, Any] = field(default_factory=dict)


MOTIONS: dict[str, Motion] = {
    "bottom burner": Motion("knob", {"site": "knob2_site", "body": "knob 2"}),
    "top burner": Motion("knob", {"site": "knob4_site", "body": "knob 4"}),
    # the lever tip swings to -x about a vertical hinge
    "light switch": Motion(
        "push",
        {
            "site": "light_site",
            "offset": np.array([0.05, -0.005, 0.0]),
            "body": "lightswitchroot",
            "goal": -0.7,
            "stop": -0.6,
            "rate": 0.08,
            "lead": 0.25,
        },
    ),
    # push the handle's left side to +x
    "slide cabinet": Motion(
        "push",
        {
            "site": "slide_site",
            "offset": np.array([-0.055, -0.01, 0.0]),
            "body": "slidelink",
            "goal": 0.44,
            "stop": 0.3,
            "rate": 0.03,
            "lead": 0.06,
        },
    ),
    "microwave": Motion(
        "door",
        {
            "site": "microhandle_site",
            "body": "microdoorroot",
            "goal": -0.9,
            "stop": -0.7,
            "yaw": 0.3,
            "rate": 0.05,
            "lead": 0.1,
        },
    ),
    "hinge cabinet": Motion("hinge_cabinet"),
    "kettle": Motion("kettle"),
}
