"""The link summary's fallback spans and fallback time follow one definition: a step on the fallback counts dt."""

from __future__ import annotations

import numpy as np
import pytest

from sim.metrics import link_summaries
from sim.results import LinkRecord, LinkSummary

DT = 0.05


def _record(on_fallback: np.ndarray) -> LinkRecord:
    t, nf = on_fallback.shape
    z = np.zeros(nf, dtype=np.int64)
    return LinkRecord(
        datalink=True, sent=np.full(nf, 10), delivered=np.full(nf, 10), lost_model=z, lost_range=z,
        lost_terrain=z, received=np.zeros((t, nf), bool), on_fallback=on_fallback,
        msg_age_s=np.zeros((t, nf)), est_err_m=np.zeros((t, nf, 3)),
    )


def test_fallback_spans_add_up_to_the_fallback_time_with_single_step_and_longer_outages() -> None:
    fb = np.zeros((40, 2), bool)
    fb[[3, 9, 20], 0] = True  # three isolated one-step outages
    fb[12:17, 0] = True  # and a five-step one
    fb[0:2, 1] = True  # from the first sample
    fb[30:, 1] = True  # to the run's end
    s0, s1 = link_summaries(_record(fb), DT)
    assert s0.fallback_entries == 4 and s1.fallback_entries == 2
    for s, f in ((s0, 0), (s1, 1)):
        assert s.fallback_time_s == pytest.approx(fb[:, f].sum() * DT)
        assert sum(b - a for a, b in s.fallback_spans_s) == pytest.approx(s.fallback_time_s, abs=1e-12)
        assert all(b > a for a, b in s.fallback_spans_s)  # no zero-length span
    np.testing.assert_allclose(s0.fallback_spans_s, np.array([(3, 4), (9, 10), (12, 17), (20, 21)]) * DT)
    np.testing.assert_allclose(s1.fallback_spans_s, np.array([(0, 2), (30, 40)]) * DT)  # [t_first, t_last + dt)


def test_no_fallback_gives_no_spans_and_zero_time() -> None:
    (s,) = link_summaries(_record(np.zeros((10, 1), bool)), DT)
    assert s.fallback_spans_s == () and s.fallback_time_s == 0.0 and s.fallback_entries == 0


def _summary(time_s: float, spans: tuple[tuple[float, float], ...]) -> LinkSummary:
    return LinkSummary(msg_age_mean_s=0.1, msg_age_p95_s=0.1, msg_age_max_s=0.1, packets_sent=1,
                       packets_delivered=1, loss_fraction=0.0, lost_to_range=0, lost_to_terrain=0,
                       longest_outage_s=0.0, fallback_time_s=time_s, fallback_entries=len(spans),
                       est_error_rms_m=0.0, est_error_max_m=0.0, fallback_spans_s=spans)


def test_link_summary_rejects_spans_that_disagree_with_the_fallback_time() -> None:
    _summary(0.15, ((1.0, 1.05), (2.0, 2.1)))  # consistent: accepted
    with pytest.raises(ValueError, match="end after it starts"):
        _summary(0.1, ((1.0, 1.0), (2.0, 2.1)))
    with pytest.raises(ValueError, match="add up to fallback_time_s"):
        _summary(0.2, ((1.0, 1.05), (2.0, 2.1)))
