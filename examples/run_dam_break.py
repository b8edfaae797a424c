"""Run the Lobovsky dam break from Python and compare sensor 1 with the measurement.

    python examples/run_dam_break.py [l0]
"""

import math
import sys

import jcmps
from jcmps import data, plotting

l0 = float(sys.argv[1]) if len(sys.argv) > 1 else 0.01
result = jcmps.run("dam_break", out="dam_break.h5", l0=l0, overrides={"run.t_end": 1.25})
print(result.summary())
H, g, rho = 0.3, 9.81, 1000.0
t, p = result.probe("sensor1")
meas = data.lobovsky_pressure("sensor1")
plotting.comparison(
    [(t * math.sqrt(g / H), p / (rho * g * H), "jcmps sensor 1", "line"),
     (meas[:, 0], meas[:, 1], "Lobovsky et al. 2014", "line")],
    "dam_break_sensor1.png", "t* = t sqrt(g/H)", "p* = p/(rho g H)", "Sensor 1 (y = 3 mm)",
)
print("wrote dam_break.h5 and dam_break_sensor1.png")
