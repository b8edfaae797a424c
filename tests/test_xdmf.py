"""The XDMF index points at datasets that exist, with the shapes it claims."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import h5py

import jcmps


def test_xdmf_points_to_the_snapshots(tmp_path):
    out = tmp_path / "db.h5"
    jcmps.run("dam_break_ko", out=out, progress=False, overrides={"run.t_end": 0.02, "run.output_interval": 0.01})
    xmf = out.with_suffix(".xmf")
    assert xmf.exists()
    root = ET.parse(xmf).getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    with h5py.File(out, "r") as f:
        n_snap, n = f["snapshots/x"].shape
        assert len(grids) == n_snap
        times = [float(g.find("Time").get("Value")) for g in grids]
        assert times == list(f["snapshots/time"][()])
        for g in grids:
            assert int(g.find("Topology").get("NumberOfElements")) == n
            names = {a.get("Name") for a in g.findall("Attribute")}
            assert names == {"p", "u", "v", "kind", "phase"}
            for item in g.iter("DataItem"):
                if item.get("Format") == "HDF":
                    file_name, path = item.text.strip().split(":")
                    assert file_name == out.name
                    assert path in f, path
                    dims = tuple(int(d) for d in item.get("Dimensions").split())
                    assert dims == f[path].shape
                    # the number type and precision it declares are the dataset's (ParaView reads raw bytes)
                    kind = {"Float": "f", "Int": "i"}[item.get("NumberType")]
                    assert f[path].dtype.kind == kind and int(item.get("Precision")) == f[path].dtype.itemsize
                elif item.get("Format") == "XML":
                    start, col, stride, _, count_row, count = (int(v) for v in re.split(r"\s+", item.text.strip()))
                    assert 0 <= start < n_snap and col == 0 and stride == 1 and count_row == 1 and count == n
        # grid k selects row k: the snapshot at its time
        for k, g in enumerate(grids):
            starts = {int(item.text.split()[0]) for item in g.iter("DataItem") if item.get("Format") == "XML"}
            assert starts == {k}
        geo = grids[-1].find("Geometry")
        assert geo.get("GeometryType") == "X_Y"
        paths = [d.text.split(":")[1] for d in geo.iter("DataItem") if d.get("Format") == "HDF"]
        assert paths == ["/snapshots/x", "/snapshots/y"]
