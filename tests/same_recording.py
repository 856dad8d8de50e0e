"""Are two recordings the same run? Every message, metadata record and attachment, field by field.

    python tests/same_recording.py A.mcap B.mcap

prints each difference (topic, frame time, field, largest difference) and the impulse totals of
both, and exits 1 if they differ. What may differ between two runs of one scene is left out: the
wall-clock seconds of /stats (`wall_time`) and the writer's library string (it names the mcap
version). Everything else, the fluid, the contacts, the colour field, the bodies, the statistics
and the stored scene, must be identical to the bit: this is what "behaviour unchanged" means
for a refactor and "reproducible" for a run.

Read with the mcap library itself rather than tsim's reader, so that a bug the two share in the
reader cannot hide a difference.
"""

import json
import sys
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from mcap.reader import make_reader

from tsim.record import topics as T
from tsim.record.reader import packed_points

# fields of /stats that are wall-clock measurements, not results
WALL_CLOCK_STATS = ("wall_time",)


def _messages(path: Path) -> dict[tuple[str, int], bytes]:
    with open(path, "rb") as f:
        r = make_reader(f)
        return {(ch.topic, m.log_time): bytes(m.data) for _, ch, m in r.iter_messages(log_time_order=True)}


def _records(path: Path) -> tuple[dict[str, dict], dict[str, bytes]]:
    with open(path, "rb") as f:
        r = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        att = {a.name: bytes(a.data) for a in r.iter_attachments()}
    return meta, att


def _cloud_difference(a: bytes, b: bytes) -> str:
    pa, pb = PointCloud(), PointCloud()
    pa.ParseFromString(a)
    pb.ParseFromString(b)
    xa, xb = packed_points(pa), packed_points(pb)
    if xa.dtype.names != xb.dtype.names:
        return f"fields {xa.dtype.names} against {xb.dtype.names}"
    if xa.shape != xb.shape:
        return f"{xa.shape[0]} points against {xb.shape[0]}"
    out = []
    for name in xa.dtype.names:
        d = np.abs(xa[name].astype(np.float64) - xb[name].astype(np.float64))
        if np.any(d > 0):
            out.append(f"{name}: {int(np.count_nonzero(d))} differ, by up to {d.max():.3g}")
    return "; ".join(out) or "the same points, other message fields differ"


def _stats(data: bytes) -> dict:
    s = json.loads(data)
    for k in WALL_CLOCK_STATS:
        s.pop(k, None)
    return s


def impulse_totals(path: Path) -> dict[int, np.ndarray]:
    """Surface id -> the summed impulse of every contact record of the recording, N s."""
    out: dict[int, np.ndarray] = {}
    for (topic, _), data in _messages(path).items():
        if topic != T.CONTACTS:
            continue
        pc = PointCloud()
        pc.ParseFromString(data)
        pts = packed_points(pc)
        if pts.shape[0] == 0:
            continue
        j = np.stack([pts["jx"], pts["jy"], pts["jz"]], axis=1).astype(np.float64)
        for s in np.unique(pts["surface"]):
            out[int(s)] = out.get(int(s), np.zeros(3)) + j[pts["surface"] == s].sum(axis=0)
    return out


def differences(a: Path, b: Path) -> list[str]:
    """Every way in which recording b is not recording a (empty: the same run)."""
    out: list[str] = []
    ma, mb = _messages(a), _messages(b)
    for key in sorted(set(ma) | set(mb)):
        topic, ns = key
        where = f"{topic} at t = {ns * 1e-9:.6g} s"
        if key not in ma or key not in mb:
            out.append(f"{where}: only in {a if key in ma else b}")
        elif ma[key] != mb[key]:
            if topic == T.STATS:
                sa, sb = _stats(ma[key]), _stats(mb[key])
                if sa != sb:
                    diff = {
                        k: (sa.get(k), sb.get(k)) for k in sa.keys() | sb.keys() if sa.get(k) != sb.get(k)
                    }
                    out.append(f"{where}: {diff}")
            elif topic in (T.FLUID, T.CONTACTS, T.RIGID_CONTACTS):
                out.append(f"{where}: {_cloud_difference(ma[key], mb[key])}")
            else:
                out.append(f"{where}: the messages differ ({len(ma[key])} and {len(mb[key])} bytes)")
    (meta_a, att_a), (meta_b, att_b) = _records(a), _records(b)
    for name in sorted(meta_a.keys() | meta_b.keys()):
        ra, rb = meta_a.get(name), meta_b.get(name)
        if ra != rb:
            keys = sorted(
                k for k in (ra or {}).keys() | (rb or {}).keys() if (ra or {}).get(k) != (rb or {}).get(k)
            )
            out.append(f"metadata {name!r}: {', '.join(keys) or 'present in one only'} differ")
    for name in sorted(att_a.keys() | att_b.keys()):
        if att_a.get(name) != att_b.get(name):
            out.append(f"attachment {name!r} differs")
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    a, b = Path(argv[0]), Path(argv[1])
    diff = differences(a, b)
    for line in diff:
        print(line)
    ta, tb = impulse_totals(a), impulse_totals(b)
    for s in sorted(ta.keys() | tb.keys()):
        ja, jb = ta.get(s, np.zeros(3)), tb.get(s, np.zeros(3))
        fmt = [np.array2string(j, precision=10) for j in (ja, jb)]
        print(f"surface {s}: sum J = {fmt[0]} and {fmt[1]}")
    n = len(_messages(a))
    print(f"{'identical' if not diff else f'{len(diff)} differences'} ({n} messages in {a.name})")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
