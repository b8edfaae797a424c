"""XDMF index of a run file, so ParaView (or VisIt) opens the particle snapshots directly.

``write(h5_path)`` writes ``FILE.xmf`` next to ``FILE.h5``: a temporal collection with one polyvertex grid per
snapshot, its geometry taken from ``snapshots/x`` and ``snapshots/y`` (hyperslabs of row k) and the attributes
p, u, v, kind and phase. The file only points into the HDF5 file; nothing is copied.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import h5py

FIELDS = (("p", "Float", 8), ("u", "Float", 8), ("v", "Float", 8), ("kind", "Int", 4), ("phase", "Int", 4))


def _slab(h5name: str, dataset: str, k: int, n_snap: int, n: int, number_type: str, precision: int) -> str:
    """A DataItem selecting row k of a (n_snap, n) dataset."""
    return (
        f'<DataItem ItemType="HyperSlab" Dimensions="{n}" Type="HyperSlab">'
        f'<DataItem Dimensions="3 2" Format="XML">{k} 0 1 1 1 {n}</DataItem>'
        f'<DataItem Dimensions="{n_snap} {n}" NumberType="{number_type}" Precision="{precision}" Format="HDF">'
        f"{h5name}:/snapshots/{dataset}</DataItem></DataItem>"
    )


def write(h5_path: str | Path) -> Path:
    """Write the XDMF index of ``h5_path``; returns its path."""
    h5_path = Path(h5_path)
    with h5py.File(h5_path, "r", swmr=True) as f:
        times = f["snapshots/time"][()]
        n_snap, n = f["snapshots/x"].shape
    name = h5_path.name
    grids = []
    for k, t in enumerate(times):
        geo = "".join(_slab(name, c, k, n_snap, n, "Float", 8) for c in ("x", "y"))
        attrs = "".join(
            f'<Attribute Name={quoteattr(fld)} AttributeType="Scalar" Center="Node">'
            f"{_slab(name, fld, k, n_snap, n, nt, prec)}</Attribute>"
            for fld, nt, prec in FIELDS
        )
        grids.append(
            f'<Grid Name="step{k}" GridType="Uniform"><Time Value="{float(t)!r}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="X_Y">{geo}</Geometry>{attrs}</Grid>'
        )
    text = (
        '<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
        '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">'
        + "\n".join(grids)
        + "</Grid></Domain></Xdmf>\n"
    )
    out = h5_path.with_suffix(".xmf")
    out.write_text(text)
    return out
