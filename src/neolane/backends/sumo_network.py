"""SUMO network of a neolane road, generated with netconvert from plain XML nodes, edges
and connections (the vehicle types are made in ``neolane.backends.sumo``: ``vtype_xml``,
``types_file``).

The road is straight along the x axis. The main road is split into edges at every
breakpoint of its geometry (``settings.geometry.Geometry``: where a lane's stretch starts
or ends, i.e. an acceleration lane's start and end and a closure's start and end, and at
every off-ramp), named ``main``, ``main2``, ``main3``, ... in driving order. Each edge has
the lanes that exist along it: SUMO's lane i of an edge is neolane's lane ``lane0 + i``,
lane0 the lowest lane that exists there (SUMO's lane 0 is the rightmost), so:

- an acceleration lane is SUMO's lane 0 of the edges over ``[pos, pos + length)``
  (neolane's lane 0 too); it ends there (no connection onwards), so SUMO's vehicles must
  leave it before its end; a one-lane on-ramp edge (``onramp``, ``onramp2``, ...; length
  ``RAMP_LENGTH``) feeds it at its start;
- a closure is its lane missing from the edges it covers, when the lane is an outer one
  there: the lane ends at the closure's start (no connection onwards) and starts again at
  its end (no connection into it). This is a work zone's taper: SUMO's vehicles in the
  closed lane see their lane end ahead and change out of it (LC2013's strategic changes,
  whose urgency grows as the end nears), or stop at its end and wait for a gap, which is
  neolane's rule ("waiting at a lane end", docs/model.md) and what drivers do at a real
  taper; after the closure the lane is a new lane that vehicles may change into. A lane
  that cannot be left out (a closed lane between two open ones) is kept on those edges
  with ``disallow="all"``, so that SUMO's lane indices stay neolane's; no vehicle may
  enter it and the lane behind it ends, as at a taper;
- an off-ramp at ``pos`` is a one-lane edge (``ramp``, ``ramp2``, ...; ``RAMP_LENGTH``)
  diverging where the edge ending at pos ends, fed by neolane's lane q_k of the off-ramp
  (the rightmost lane at pos).

Between consecutive main edges each lane that exists on both is connected to itself.
Edge lengths are set explicitly and internal junction lanes are disabled
(``--no-internal-links``), so SUMO's lane position on an edge starting at x0 is neolane's
x - x0. The paper's road gives the network it always had: one edge ``main``, or ``main``
(0 to ramp_pos), ``main2`` (ramp_pos to length) and ``ramp`` from lane 0. Networks are
cached by their road parameters (the paper's road by the key it always had).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry
from neolane.sumo_names import LANE_WIDTH, layout

RAMP_LENGTH = 100.0
"""Length of an off-ramp and an on-ramp edge [m] (vehicles on an off-ramp have left the
highway)."""


def _cache_dir() -> Path:
    root = os.environ.get("NEOLANE_SUMO_CACHE")
    if root:
        path = Path(root)
    else:
        path = Path(tempfile.gettempdir()) / f"neolane-sumo-{os.getuid()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def sumo_tool(name: str) -> str:
    """Path of a SUMO program (``sumo``, ``netconvert``): the eclipse-sumo wheel's, else
    $SUMO_HOME/bin, else PATH; ParamError when none is found."""
    try:
        import sumo  # the eclipse-sumo wheel

        cand = Path(sumo.SUMO_HOME) / "bin" / name
        if cand.exists():
            return str(cand)
    except ImportError:
        pass
    home = os.environ.get("SUMO_HOME")
    if home and (Path(home) / "bin" / name).exists():
        return str(Path(home) / "bin" / name)
    found = shutil.which(name)
    if found:
        return found
    raise ParamError(f"backend sumo: {name} not found: pip install 'neolane[sumo]'")


def road_key(spec: RunSpec, speed_limit: float) -> str:
    """The cache key of a road's network: length, lanes, ramp_pos and speed limit, and on
    a road other than the paper's its on-ramps, off-ramps, closures and routed share."""
    r = spec.road
    text = f"v1|{r.length!r}|{r.n_lanes}|{r.ramp_pos!r}|{speed_limit!r}"
    geo = Geometry.of(spec)
    if not geo.plain:
        text += f"|{geo.onramps!r}|{geo.offramps!r}|{geo.closures!r}"
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def plain_xml(geo: Geometry, speed: float) -> tuple[str, str, str]:
    """The node, edge and connection files (netconvert's plain XML) of the road ``geo``
    with the speed limit ``speed`` [m/s]."""
    lay = layout(geo)
    main = lay.main
    inner = [f"nd{k + 1}" if k else "nd" for k in range(len(main) - 1)]
    at = ["n0"] + inner + ["n1"]  # the node at each edge's start, then the road end
    nodes = ['<nodes>', '  <node id="n0" x="0" y="0" type="priority"/>']
    nodes += [f'  <node id="{n}" x="{e.start}" y="0" type="priority"/>'
              for n, e in zip(inner, main[1:])]
    nodes.append(f'  <node id="n1" x="{geo.length}" y="0" type="priority"/>')
    edges = ['<edges>']
    for k, e in enumerate(main):
        edges.append(f'  <edge id="{e.id}" from="{at[k]}" to="{at[k + 1]}" '
                     f'numLanes="{e.n_lanes}" speed="{speed}" length="{e.end - e.start}" '
                     f'width="{LANE_WIDTH}"' + ('/>' if not e.closed else '>'))
        if e.closed:
            edges += [f'    <lane index="{ln - e.lane0}" disallow="all"/>' for ln in e.closed]
            edges.append('  </edge>')
    cons = ['<connections>']
    ramps_after = {}
    for j, (edge, after, lane) in enumerate(lay.offramps):
        ramps_after.setdefault(after, []).append((j, edge, lane))
    for k, e in enumerate(main):
        nxt = main[k + 1] if k + 1 < len(main) else None
        if nxt is not None:
            cons += [f'  <connection from="{e.id}" to="{nxt.id}" fromLane="{ln - e.lane0}" '
                     f'toLane="{ln - nxt.lane0}"/>'
                     for ln in e.lanes() if e.open(ln) and nxt.open(ln)]
        for j, edge, lane in ramps_after.get(k, []):
            pos = geo.offramps[j][0]
            tail = "nr" if j == 0 else f"nr{j + 1}"
            nodes.append(f'  <node id="{tail}" x="{pos + RAMP_LENGTH * 0.9}" '
                         f'y="{-RAMP_LENGTH * 0.4}" type="priority"/>')
            edges.append(f'  <edge id="{edge}" from="{at[k + 1]}" to="{tail}" numLanes="1" '
                         f'speed="{speed}" length="{RAMP_LENGTH}" width="{LANE_WIDTH}"/>')
            src = lane if e.open(lane) else e.lane0
            cons.append(f'  <connection from="{e.id}" to="{edge}" fromLane="{src - e.lane0}" '
                        f'toLane="0"/>')
    for j, (edge, k) in enumerate(lay.onramps):
        pos = main[k].start
        head = "no" if j == 0 else f"no{j + 1}"
        nodes.append(f'  <node id="{head}" x="{pos - RAMP_LENGTH * 0.9}" '
                     f'y="{-RAMP_LENGTH * 0.4}" type="priority"/>')
        edges.append(f'  <edge id="{edge}" from="{head}" to="{at[k]}" numLanes="1" '
                     f'speed="{speed}" length="{RAMP_LENGTH}" width="{LANE_WIDTH}"/>')
        cons.append(f'  <connection from="{edge}" to="{main[k].id}" fromLane="0" '
                    f'toLane="0"/>')
    nodes.append('</nodes>')
    edges.append('</edges>')
    cons.append('</connections>')
    return tuple("\n".join(part) + "\n" for part in (nodes, edges, cons))


def build_network(spec: RunSpec, speed_limit: float | None = None) -> Path:
    """The .net.xml of the spec's road (:func:`plain_xml`; cached by :func:`road_key`)."""
    speed = float(spec.idm.v0 if speed_limit is None else speed_limit)
    out_dir = _cache_dir() / road_key(spec, speed)
    net = out_dir / "road.net.xml"
    if net.exists():
        return net
    files = dict(zip(("road.nod.xml", "road.edg.xml", "road.con.xml"),
                     plain_xml(Geometry.of(spec), speed)))
    tmp = Path(tempfile.mkdtemp(dir=_cache_dir()))
    for name, text in files.items():
        (tmp / name).write_text(text)
    cmd = [sumo_tool("netconvert"), "--node-files", str(tmp / "road.nod.xml"),
           "--edge-files", str(tmp / "road.edg.xml"),
           "--connection-files", str(tmp / "road.con.xml"),
           "--output-file", str(tmp / "road.net.xml"),
           "--no-internal-links", "true", "--no-turnarounds", "true",
           "--offset.disable-normalization", "true", "--no-warnings", "true"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"netconvert failed: {res.stderr.strip()}")
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in (*files, "road.net.xml"):
        os.replace(tmp / name, out_dir / name)  # road.net.xml last: its presence = complete
    shutil.rmtree(tmp, ignore_errors=True)
    return net
