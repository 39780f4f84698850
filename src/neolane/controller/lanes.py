"""The lanes of a corridor road as the compiled simulators read them (docs/model.md,
"Corridor roads").

``geo`` is the array of settings.geometry.Geometry.compiled() (stretches per lane, the
off-ramps, the entrances, the blockage, in one flat array), or None on a plain road (the
paper's). The functions made with :func:`by_road` give the plain road's answer where
their first argument (geo, or a context) is None: numba picks their implementation by
its type, so the paper's runs compile without the geometry. Positions [m].

- A vehicle's stretch is the stretch of its lane with start <= x <= end (closed at the
  end, where the overlap guard may leave it); a lane "exists at x" for a change into it
  when start <= x < end (a stretch to the road end: start <= x; its end is +inf).
- Neighbours count only within the stretch: a leader j only if x[j] <= end, a follower
  only if x[j] >= start. A missing leader is the lane-end obstacle (front at end +
  length, speed 0) where the stretch ends before the road end; a missing follower is the
  back sentinel (x = -inf).

The lookups run per vehicle and step, inlined: every array an inlined function takes
costs an atomic reference count in and out of it (numba), so the geometry is one array,
and the engine passes it (and the vehicles' off-ramps) as :func:`borrowed` views, whose
counts are no-ops.
"""

import functools
import math
import warnings

from numba import njit, types
from numba.core import cgutils
from numba.core.errors import NumbaIRAssumptionWarning
from numba.extending import intrinsic, overload

from neolane.codes import INCIDENT_KINDS
from neolane.settings.geometry import (
    G_BLK_LANE, G_BLK_POS, G_ENTR, G_LANES, G_OFF, G_SEG, G_WIDTH, G_N_ENTR, N_HEADER,
    S_CAUSE, S_DIST, S_HI, S_LO, S_SEEK, S_SIDE_LEFT, S_SIDE_RIGHT, SEG_FIELDS,
)

# numba's pedantic SSA check warns about the variables of an inlined overload's branches
# (its own test expects none; the IR is consistent: the corridor runs are reproducible,
# the paper's runs, whose overloads here have no branch, bitwise as before)
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)

LO, HI, DIST, H_END, RAMP_POS, RAMP_LANE, SEEK_DIR, SEEK_FAIL, SIDE_RIGHT, SIDE_LEFT = range(10)
"""Fields of a vehicle's context (:func:`context`): its stretch's start and end [m], the
lanes from its lane to the nearest lane that exists at that end, h_end of its lane [m],
its off-ramp's position [m] and lane (+inf and -1 when not routed), the direction of its
gap seeking (-1 right, +1 left, 0 none) and that one's failure point [m], and the lanes
from the lane on its right and on its left to the nearest lane that exists at the end."""
INCIDENT_NONE = INCIDENT_KINDS.index("none")


def by_road(plain, on="geo"):
    """Decorator: the decorated Python function (a corridor road's rule) becomes one of
    compiled code only that is ``plain`` (a Python function of the same arguments) where
    its argument named ``on`` (without one: its first, a context) is None (a plain road),
    itself otherwise: an overload, inlined, whose implementation numba picks by that
    argument's type."""
    def make(corridor):
        names = corridor.__code__.co_varnames[:corridor.__code__.co_argcount]
        where = names.index(on) if on in names else 0

        def stub(*args):
            raise TypeError(f"{corridor.__name__}: compiled code only")

        def pick(*args):
            return plain if isinstance(args[where], types.NoneType) else corridor

        functools.update_wrapper(stub, corridor)  # the name, the docstring, the signature
        overload(stub, inline="always")(functools.update_wrapper(pick, corridor))
        return stub
    return make


@intrinsic
def _borrow(typingctx, a):
    """A view of array ``a`` without its reference count (meminfo and parent NULL): valid
    while ``a`` lives, its counts no-ops."""
    if not isinstance(a, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(a)(context, builder, value=args[0])
        view = context.make_array(a)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(view, name, getattr(src, name))
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()
    return a(a), codegen


def _no_geometry(geo):
    return None


@by_road(_no_geometry)
def borrowed(geo):
    """geo as the engine passes it on (None on a plain road): a view without reference
    counting (valid while geo lives)."""
    return _borrow(geo)


def _plain_lanes(p, geo):
    return p.road_n_lanes


@by_road(_plain_lanes)
def n_lanes(p, geo):
    """Lanes of the simulation: road.n_lanes on a plain road, else the geometry's (the
    main lanes and, with on-ramps, the acceleration lane 0). p: the run record."""
    return int(geo[G_LANES])


@by_road(_plain_lanes)
def n_entrances(p, geo):
    """Entrances (insertion queues): the lanes on a plain road, else the geometry's."""
    return int(geo[G_N_ENTR])


@njit(cache=True, inline="always")
def entrance(geo, e):
    """(lane, position [m]) of entrance e."""
    j = int(geo[G_ENTR]) + 2 * e
    return int(geo[j]), geo[j + 1]


@njit(cache=True, inline="always")
def off_pos(geo, k):
    """Position [m] of off-ramp k."""
    return geo[int(geo[G_OFF]) + 2 * k]


@njit(cache=True, inline="always")
def off_lane(geo, k):
    """The lane off-ramp k is reached from."""
    return int(geo[int(geo[G_OFF]) + 2 * k + 1])


@njit(cache=True, inline="always")
def stretch(geo, lane, x):
    """Where in geo the fields (S_LO ...) of the stretch of ``lane`` holding x [m] start
    (start <= x <= end), -1: none."""
    j = int(geo[G_SEG]) + lane * int(geo[G_WIDTH]) * SEG_FIELDS
    for _ in range(int(geo[N_HEADER + lane])):
        if geo[j + S_LO] <= x <= geo[j + S_HI]:
            return j
        j += SEG_FIELDS
    return -1


@njit(cache=True, inline="always")
def open_stretch(geo, lane, x):
    """Where in geo the fields of the stretch where ``lane`` exists at x [m] start
    (start <= x < end), -1: none (also for a lane outside the road)."""
    if lane < 0 or lane >= int(geo[G_LANES]):
        return -1
    j = int(geo[G_SEG]) + lane * int(geo[G_WIDTH]) * SEG_FIELDS
    for _ in range(int(geo[N_HEADER + lane])):
        if geo[j + S_LO] <= x < geo[j + S_HI]:
            return j
        j += SEG_FIELDS
    return -1


def _plain_exists(geo, lane, x):
    return True


@by_road(_plain_exists)
def exists(geo, lane, x):
    """Whether a change into ``lane`` at x [m] is considered: always on a plain road (the
    caller checks the lane index), else whether the lane exists at x."""
    return open_stretch(geo, lane, x) >= 0


@njit(cache=True, inline="always")
def lane_end(geo, lane, x):
    """(end [m], cause) of the stretch of ``lane`` holding x: +inf and 0 when it runs to
    the road end (cause: settings.geometry.ONRAMP_END or CLOSURE_START)."""
    j = stretch(geo, lane, x)
    if j < 0:
        return math.inf, 0
    return geo[j + S_HI], int(geo[j + S_CAUSE])


def _plain(ctx):
    return True


def _not_plain(ctx):
    return False


def is_plain(ctx):
    """Whether ctx (a context, a mandatory context, geo) is None, as a constant of compiled
    code (compiled code only): a branch on it compiles only the road's side."""
    raise TypeError("is_plain: compiled code only")


@overload(is_plain, inline="always")
def _is_plain(ctx):
    return _plain if isinstance(ctx, types.NoneType) else _not_plain


def _no_ramps(geo, ramp):
    return None


@by_road(_no_ramps)
def ramps(geo, ramp):
    """The vehicles' off-ramps (by id) as the lane-change phase reads them: None on a plain
    road (no array passed along), else ``ramp`` (a view without reference counting)."""
    return _borrow(ramp)


def _plain_fail_position(geo, ramp, i, fail_pos, fail_offset):
    return fail_pos


@by_road(_plain_fail_position)
def fail_position(geo, ramp, i, fail_pos, fail_offset):
    """The position [m] from which routed vehicle i makes no lane change and, outside its
    off-ramp's lane, fails: fail_pos (ramp_pos - fail_offset) on a plain road, else its
    own off-ramp's position (ramp[i], an index of the off-ramps) - fail_offset."""
    return off_pos(geo, ramp[i]) - fail_offset


def _no_context(geo, ramp, i, lane, x, routed, fail_offset, x_safe):
    return None


@by_road(_no_context)
def context(geo, ramp, i, lane, x, routed, fail_offset, x_safe):
    """Vehicle i's context at x [m] in ``lane`` (fields LO..SIDE_LEFT), None on a plain
    road. h_end = end - x - (dist - 1) x_safe where its stretch ends before the road end
    (+inf otherwise); gap seeking follows the nearer failure point of (routed, outside its
    off-ramp's lane q: towards q, r - fail_offset) and (its lane ends: towards the nearest
    lane that exists there, settings.geometry's S_SEEK, the end), the routed one on a
    tie."""
    j = stretch(geo, lane, x)
    lo = geo[j + S_LO]
    hi = geo[j + S_HI]
    dist = int(geo[j + S_DIST])
    h_end = math.inf
    seek_dir = 0
    seek_fail = math.inf
    if hi < math.inf:
        h_end = hi - x - (dist - 1) * x_safe
        seek_dir = int(geo[j + S_SEEK])
        if seek_dir != 0:
            seek_fail = hi
    r = math.inf
    q = -1
    if routed:
        r = off_pos(geo, ramp[i])
        q = off_lane(geo, ramp[i])
        fail = r - fail_offset
        if lane != q and fail <= seek_fail:
            seek_dir = 1 if q > lane else -1
            seek_fail = fail
    return (lo, hi, dist, h_end, r, q, seek_dir, seek_fail, int(geo[j + S_SIDE_RIGHT]),
            int(geo[j + S_SIDE_LEFT]))


def _no_target(geo, lane, x, x_safe):
    return None


@by_road(_no_target)
def target(geo, lane, x, x_safe):
    """(start, end, h_end [m]) of the stretch where ``lane`` exists at x [m] (the caller
    checked :func:`exists`), None on a plain road; h_end as in :func:`context`."""
    j = open_stretch(geo, lane, x)
    hi = geo[j + S_HI]
    h_end = math.inf
    if hi < math.inf:
        h_end = hi - x - (geo[j + S_DIST] - 1.0) * x_safe
    return geo[j + S_LO], hi, h_end


def _plain_leader(ctx, xl, vl, length):
    return xl, vl


@by_road(_plain_leader)
def leader(ctx, xl, vl, length):
    """The effective leader (x [m], v [m/s]) of a stretch (ctx: a context or target, its
    start and end first; None: plain road, the leader as it is) whose nearest vehicle
    ahead is at xl, vl: that one within the stretch, else the lane-end obstacle (front at
    end + length, speed 0), else none (xl = +inf)."""
    if xl > ctx[HI]:
        return ctx[HI] + length, 0.0
    return xl, vl


def _plain_follower(ctx, x_fol, fol, back):
    return fol


@by_road(_plain_follower)
def follower(ctx, x_fol, fol, back):
    """The effective follower id: fol (at x_fol [m]) when within the stretch of ctx (its
    start first; None: plain road), else the back sentinel ``back``."""
    if x_fol >= ctx[LO]:
        return fol
    return back


@njit(cache=True, inline="always")
def side_distance(mc, d):
    """From the vehicle's context mc: the lanes from the lane next to its own on side d
    (-1 right, +1 left) to the nearest lane that exists where its stretch ends."""
    return mc[SIDE_LEFT] if d > 0 else mc[SIDE_RIGHT]


def _no_mandatory(mc, tc):
    return None


@by_road(_no_mandatory)
def mandatory(mc, tc):
    """The mandatory context of a change (incentive.neo_terms): (h_end of the current
    lane, h_end of the target lane, off-ramp position, its lane, the nearest mandatory
    point for annealing: min(lane end, off-ramp)) from the vehicle's context mc and the
    target's tc; None on a plain road."""
    return mc[H_END], tc[2], mc[RAMP_POS], mc[RAMP_LANE], min(mc[HI], mc[RAMP_POS])


def _no_blockage(p, geo):
    return False


@by_road(_no_blockage)
def closure_blockage(p, geo):
    """Whether the broadcast describes the first closure (a corridor road without an
    incident vehicle, kind none, with a closure) rather than the incident vehicle."""
    return p.incident_kind == INCIDENT_NONE and geo[G_BLK_LANE] >= 0.0


def _incident_lane(p, geo):
    return p.incident_lane


@by_road(_incident_lane)
def blockage_lane(p, geo):
    """The lane of the broadcast's blockage: the first closure's (closure_blockage), else
    the incident's."""
    if p.incident_kind == INCIDENT_NONE and geo[G_BLK_LANE] >= 0.0:
        return int(geo[G_BLK_LANE])
    return p.incident_lane


@njit(cache=True, inline="always")
def blockage_pos(geo):
    """Position [m] of the first closure's start (+inf: no closure)."""
    return geo[G_BLK_POS]


@njit(cache=True)
def first_not_ahead(order, cnt, lane, x, xi):
    """Index in ``order[lane]`` of the first entry at position <= xi (binary search over
    1..cnt[lane] + 1; the back sentinel at -inf always qualifies)."""
    lo = 1
    hi = cnt[lane] + 1
    while lo < hi:
        mid = (lo + hi) // 2
        if x[order[lane, mid]] > xi:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def first_behind(order, cnt, lane, x, pos):
    """Index in ``order[lane]`` after every vehicle at x >= pos [m] (binary search; the
    back sentinel at -inf always qualifies)."""
    lo = 1
    hi = cnt[lane] + 1
    while lo < hi:
        mid = (lo + hi) // 2
        if x[order[lane, mid]] >= pos:
            lo = mid + 1
        else:
            hi = mid
    return lo
