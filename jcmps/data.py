"""Reference data, read in place from the shared data folder.

The folder is ``$JCMPS_DATA`` if set, else ``../shared/data`` relative to the current directory, else
``../shared/data`` beside the repository. Its README holds the provenance of every file. A missing file raises
``DataMissing`` with the path that was searched, so a validation or a test says clearly that it could not run.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


class DataMissing(FileNotFoundError):
    """A reference data file is not where the data path says."""


def data_dir() -> Path:
    """The reference data folder (``$JCMPS_DATA``, else ``../shared/data``)."""
    env = os.environ.get("JCMPS_DATA")
    if env:
        return Path(env)
    here = Path.cwd() / ".." / "shared" / "data"
    if here.exists():
        return here.resolve()
    return (Path(__file__).resolve().parents[2] / "shared" / "data").resolve()


def path(relative: str) -> Path:
    p = data_dir() / relative
    if not p.exists():
        raise DataMissing(
            f"reference data {relative!r} not found under {data_dir()} (set JCMPS_DATA to the shared data folder)"
        )
    return p


def _table(relative: str) -> np.ndarray:
    """Numeric rows of a CSV/whitespace table, skipping '#' comments and non-numeric header lines."""
    rows = []
    for line in path(relative).read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            continue  # a header line
    return np.array(rows)


def ko_front_mps() -> np.ndarray:
    """Koshizuka & Oka (1996) MPS computation: columns T = t √(2g/L), Z = x/L."""
    return _table("dambreak2d_koshizuka_oka_1996/pysph_ko1996_mps_surge_front_numerical.csv")


def ko_front_experiment() -> np.ndarray:
    """Koshizuka & Oka (1996) experiment: columns T = t √(2g/L), Z = x/L."""
    return _table("dambreak2d_koshizuka_oka_1996/pysph_ko1996_surge_front.csv")


def mm_front(a_inch: str = "2.25") -> np.ndarray:
    """Martin & Moyce (1952), n² = 2 column of width a: columns T = t √(2g/a), Z = x/a."""
    return _table(f"dambreak2d_martin_moyce_1952/pysph_mm1952_n2_2_a{a_inch}in_surge_front.csv")


LOBOVSKY_SENSOR_FILES = {  # the files' own headers name the sensors; numbering is reversed
    "sensor1": "Fig18_peak_event_5_sensors_5.dat",
    "sensor2": "Fig18_peak_event_5_sensors_4.dat",
    "sensor2L": "Fig18_peak_event_5_sensors_3.dat",
    "sensor3": "Fig18_peak_event_5_sensors_2.dat",
    "sensor4": "Fig18_peak_event_5_sensors_1.dat",
}


def lobovsky_pressure(sensor: str) -> np.ndarray:
    """One measured run of Lobovsky et al. (2014), H = 0.3 m: columns t* = t √(g/H), p* = p/(ρ g H)."""
    if sensor not in LOBOVSKY_SENSOR_FILES:
        raise KeyError(f"unknown Lobovsky sensor {sensor!r}; known: {', '.join(LOBOVSKY_SENSOR_FILES)}")
    rel = f"dambreak2d_lobovsky2014/pressure_H300/{LOBOVSKY_SENSOR_FILES[sensor]}"
    header = path(rel).read_text().splitlines()[0]
    expected = "sensor " + sensor.removeprefix("sensor")
    if expected not in header:
        raise ValueError(f"{rel}: header {header!r} does not name {expected!r}")
    return _table(rel)


def lobovsky_sensor2_band() -> np.ndarray:
    """Sensor 2 statistics over the repeated runs: columns t*, p* 2.5 %, median, 97.5 %."""
    return _table("dambreak2d_lobovsky2014/pressure_H300/Fig31_sensor2_percentiles_2.5_50_97.5.csv")
