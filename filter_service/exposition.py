"""Each epoch's JSON line as Prometheus metric families (what ``/metrics`` says of the last epoch):
the run and its state, the estimate, the frames and faults, the link, the feed and its losses."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from prometheus_client.core import Metric

STATES = ("WAITING", "ALIGNING", "CONVERGED", "FAULT")


def epoch_families(record: Mapping[str, object], epochs_seen: int, raised: Mapping[str, int]) -> Iterator[Metric]:
    """The metric families of one epoch's JSON line (:meth:`~.results.EpochResult.to_json`'s object),
    ``epochs_seen`` epochs in, ``raised`` the times each fault was raised so far."""
    yield from _families(cast("dict[str, Any]", record), epochs_seen, raised)  # (the JSON's known shape)


def _families(record: dict[str, Any], epochs_seen: int, raised: Mapping[str, int]) -> Iterator[Any]:
    yield from _run_families(record, epochs_seen)
    yield from _estimate_families(record)
    yield from _frame_and_fault_families(record, raised)
    yield from _link_families(record.get("link"))
    yield from _feed_families(record.get("feed"))
    yield from _azimuth_families(record.get("azimuth"))


def _run_families(record: dict[str, Any], epochs_seen: int) -> Iterator[Any]:
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

    epochs = CounterMetricFamily("sdins_epochs", "Epochs closed (one JSON line each)")
    epochs.add_metric([], float(epochs_seen))
    last = GaugeMetricFamily("sdins_epoch", "The last epoch's number")
    last.add_metric([], float(record["epoch"]))
    yield last
    yield epochs
    t = GaugeMetricFamily("sdins_time_seconds", "The last epoch's time on the IMU's clock, s")
    t.add_metric([], float(record["t_s"]))
    yield t
    state = GaugeMetricFamily("sdins_state", "The service's state (1 for the one it is in)", labels=["state"])
    for name in STATES:
        state.add_metric([name], 1.0 if record["state"] == name else 0.0)
    yield state


def _estimate_families(record: dict[str, Any]) -> Iterator[Any]:
    from prometheus_client.core import GaugeMetricFamily

    for key, metric, text in (
        ("est_arcsec", "sdins_estimate_arcsec", "The body's estimated angle, arcsec"),
        ("sigma_arcsec", "sdins_sigma_arcsec", "The estimate's 1-sigma, arcsec (alpha: azimuth; beta, gamma: level)"),
        ("truth_arcsec", "sdins_truth_arcsec", "The emulator's truth, arcsec (only when it sends one)"),
    ):
        values = record.get(key)
        if values:
            g = GaugeMetricFamily(metric, text, labels=["angle"])
            for angle, v in values.items():
                g.add_metric([angle], float(v))
            yield g
    if record.get("nis") is not None:
        nis = GaugeMetricFamily("sdins_nis", "The last update's normalised innovation squared (2 dof)")
        nis.add_metric([], float(record["nis"]))
        yield nis


def _frame_and_fault_families(record: dict[str, Any], raised: Mapping[str, int]) -> Iterator[Any]:
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

    frames = CounterMetricFamily("sdins_frames", "Frames received, by class", labels=["class"])
    for cls, n in record["frames"].items():
        frames.add_metric([cls], float(n))
    yield frames
    faults = CounterMetricFamily("sdins_faults", "Times each fault was raised, by reason", labels=["reason"])
    active = GaugeMetricFamily("sdins_fault_active", "Faults active at the last epoch, by reason", labels=["reason"])
    now = set(record["faults"])
    for reason in sorted(raised):
        faults.add_metric([reason], float(raised[reason]))
        active.add_metric([reason], 1.0 if reason in now else 0.0)
    yield faults
    yield active
    imputed = CounterMetricFamily("sdins_imputed", "Samples imputed for losses, by kind", labels=["kind"])
    for kind, n in record["imputed"].items():
        imputed.add_metric([kind], float(n))
    yield imputed


def _link_families(link: dict[str, Any] | None) -> Iterator[Any]:
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

    if link:
        for key in ("frames", "acks", "naks", "noise_lines", "noise_bytes"):
            if isinstance(link.get(key), int | float):
                c = CounterMetricFamily(f"sdins_link_{key}", f"The SLCAN link's {key.replace('_', ' ')}")
                c.add_metric([], float(link[key]))
                yield c
        lost = GaugeMetricFamily("sdins_link_lost", "1 while the link is lost")
        lost.add_metric([], 1.0 if link.get("lost") else 0.0)
        yield lost


def _feed_families(feed: dict[str, Any] | None) -> Iterator[Any]:
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

    if feed:
        g = GaugeMetricFamily(
            "sdins_feed", "The feed's numeric counters (the JSON line's feed object)", labels=["field"]
        )
        for key, v in feed.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                g.add_metric([key], float(v))
        yield g
        samples = feed.get("samples") or {}
        c = CounterMetricFamily(
            "sdins_feed_samples",
            "The feed's samples of its time base by kind (lost, imputed, bridged, ...)",
            labels=["kind"],
        )
        for key, v in samples.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                c.add_metric([key], float(v))
        yield c
        gaps = samples.get("gaps") or {}
        if gaps:
            c = CounterMetricFamily(
                "sdins_feed_gaps", "Runs of bridged samples, by length (samples)", labels=["length"]
            )
            for key, v in gaps.items():
                c.add_metric([key], float(v))
            yield c
        share = samples.get("sigma_share") or {}
        if share:
            g = GaugeMetricFamily(
                "sdins_loss_sigma_share", "The share of the level's sigma the feed's losses added", labels=["angle"]
            )
            for key, v in share.items():
                g.add_metric([key], float(v))
            yield g


def _azimuth_families(az: dict[str, Any] | None) -> Iterator[Any]:
    from prometheus_client.core import GaugeMetricFamily

    if az:
        conv = GaugeMetricFamily("sdins_azimuth_converged", "1 when the azimuth is converged")
        conv.add_metric([], 1.0 if az.get("converged") else 0.0)
        yield conv
