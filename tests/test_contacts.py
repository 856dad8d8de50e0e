"""The frame's impulse log: the steps' records summed per (surface, face, cell) as they come
(sim.contacts), against the same records aggregated at the frame with numpy."""

import numpy as np

from tsim.sim.contacts import ContactAccumulator


def _records(rng, m: int, cells: int) -> tuple[np.ndarray, np.ndarray]:
    keys = np.stack([rng.integers(0, 3, m), rng.integers(0, 40, m), rng.integers(0, cells, m)], axis=1)
    vec = rng.normal(size=(m, 9))
    vec[rng.random(m) < 0.05, :3] = 0.0  # some records carry no impulse (their weight is 1e-300)
    return keys.astype(np.int64), vec


def _aggregated(steps: list[tuple[float, np.ndarray, np.ndarray]]):
    """The log as numpy makes it from all the frame's records at once: np.unique's rows and
    inverse, np.bincount's sums (the accumulator must add in the same order)."""
    keys = np.concatenate([k for _, k, _ in steps])
    vec = np.concatenate([v for _, _, v in steps])
    tt = np.concatenate([np.full(k.shape[0], t) for t, k, _ in steps])
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    m = uniq.shape[0]
    w = np.linalg.norm(vec[:, :3], axis=1) + 1e-300
    wsum = np.bincount(inv, weights=w, minlength=m)

    def wmean(col):
        return np.bincount(inv, weights=w * col, minlength=m) / wsum

    nr = np.stack([wmean(vec[:, 6 + d]) for d in range(3)], 1)
    nr /= np.maximum(np.linalg.norm(nr, axis=1, keepdims=True), 1e-300)
    return {
        "t": wmean(tt),
        "point": np.stack([wmean(vec[:, 3 + d]) for d in range(3)], 1),
        "normal": nr,
        "impulse": np.stack([np.bincount(inv, weights=vec[:, d], minlength=m) for d in range(3)], 1),
        "surface": uniq[:, 0],
        "face": uniq[:, 1],
        "count": np.bincount(inv, minlength=m),
    }


def test_the_frame_log_is_numpys_aggregation_to_the_bit() -> None:
    # three frames: a few keys, then many more than the table's first capacity (it grows and
    # re-hashes mid-frame), then a frame after a discarded one; equal to the bit, as the
    # recordings' identity across this change needs (tests/same_recording.py)
    rng = np.random.default_rng(7)
    acc = ContactAccumulator(("walls", "terrain", "block"))
    total = np.zeros((3, 3))
    t = 0.0
    for steps, m, cells in ((3, 20, 5), (6, 4000, 3000), (0, 0, 0), (4, 500, 100)):
        kept = []
        for _ in range(steps):
            t += 1e-3
            keys, vec = _records(rng, m, cells)
            acc.add(t, keys, vec, None)
            np.add.at(total, keys[:, 0], vec[:, :3])
            kept.append((t, keys, vec))
        if not kept:  # a frame that does not report its contacts: its records dropped, totals kept
            t += 1e-3
            keys, vec = _records(rng, 300, 50)
            acc.add(t, keys, vec, None, keep=False)
            np.add.at(total, keys[:, 0], vec[:, :3])
            acc.add(t, keys, vec, None)
            np.add.at(total, keys[:, 0], vec[:, :3])
            acc.discard()
            assert acc.last_step is None and acc.frame().n == 0
            continue
        assert acc.last_step[2] == t
        log, want = acc.frame(), _aggregated(kept)
        for name, value in want.items():
            assert np.array_equal(getattr(log, name), value), name
        assert acc.last_step is None
        assert np.array_equal(acc.total, total)  # np.add.at's sums, in the records' order
    assert acc.frame().n == 0  # nothing since the last frame
