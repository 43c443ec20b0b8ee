"""The cross-window leaks a cut of windows could have, checked after the fact: two overlapping
windows of one target, a window's target in an overlapping window's context or calibration
history (:func:`leak_violations`; empty on a leak-free split)."""

from __future__ import annotations

import numpy as np

from oostraj_bench.data.samples import WindowSet


def leak_violations(ws: WindowSet, history: int = 0) -> list[str]:
    """The cross-window leaks among the windows of ``ws`` (one split), as one line each.

    Two windows of a scene overlap when their starts differ by less than ``L = T_obs + T_pred``
    frames. A violation is (1) two overlapping windows of the same target, (2) a window's target
    in the context of an overlapping window, or, where ``ws`` has a calibration history of
    ``history`` frames, (3) a window's target among the calibration agents of a window starting
    at ``s`` whose span ``[s - history, s + L)`` overlaps its frames. Empty: leak-free.
    """
    tr = ws.truth
    L = ws.inputs.target_sensor.shape[1] + int(ws.inputs.horizon)
    keys = tr.window_key
    out: list[str] = []
    # (1) consecutive windows of one target, sorted by start: any overlap shows in a consecutive pair
    tgt = np.char.add(np.char.add(tr.scene_id.astype(str), "\x00"), tr.target_id.astype(str))
    order = np.lexsort((tr.start, tgt))
    same = tgt[order][1:] == tgt[order][:-1]
    close = np.diff(tr.start[order]) < L
    for i in np.flatnonzero(same & close):
        out.append(f"windows {keys[order[i]]} and {keys[order[i + 1]]}: the same target, overlapping in time")
    # (2), (3): an agent's appearances in other windows' slots, against its own target windows
    slots = [(tr.context_id, 0, "context")]
    if history and tr.calib_id is not None:
        slots.append((tr.calib_id, history, "calibration"))
    for ids, before, what in slots:
        w, j = np.nonzero(ids != "")
        if w.size == 0:
            continue
        who = np.char.add(np.char.add(tr.scene_id[w].astype(str), "\x00"), ids[w, j].astype(str))
        codes, inv = np.unique(np.concatenate([who, tgt]), return_inverse=True)
        c_slot, c_tgt = inv[: who.size], inv[who.size:]
        span = np.int64(4 * (int(np.abs(tr.start).max()) + L + before + 1))
        key_slot = c_slot * span + (tr.start[w] + span // 2)
        srt = np.argsort(key_slot, kind="stable")
        ks = key_slot[srt]
        # slot window at s' overlaps the target window at s iff s - L < s' + L... i.e. s' in (s - L, s + L + before)
        lo = c_tgt * span + (tr.start - L + 1 + span // 2)
        hi = c_tgt * span + (tr.start + L + before - 1 + span // 2)
        left, right = np.searchsorted(ks, lo, "left"), np.searchsorted(ks, hi, "right")
        for i in np.flatnonzero(right > left):
            for m in srt[left[i]:right[i]]:
                if w[m] != i:
                    out.append(f"window {keys[i]}: its target is a {what} agent of window {keys[w[m]]}")
    return out
