"""The QNILC method's options (core/campaign/qnilcoptions.py and each part's): every bad value and
every combination in which a part would silently do nothing is refused when the options are
made, in one line naming the field; the presets round-trip through their plain form."""
from __future__ import annotations

from dataclasses import replace

import pytest

from ilc_drivefile.core.campaign import (DEFAULT_PRESET, QNILC_PRESETS, BandGainOptions, CampaignConfig,
                                         CampaignError, GlobalGainOptions, QnilcOptions, SafeguardOptions,
                                         ScheduleOptions)
from ilc_drivefile.core.campaign.shapers import (SHAPERS, BandChannelGainOptions, ChannelGainOptions, ContactOptions,
                                                 DriftOptions, InitialShapeOptions, NonlinearityGateOptions,
                                                 WindowGainOptions)

DEFAULT = QNILC_PRESETS[DEFAULT_PRESET]


@pytest.mark.parametrize("make,field", [
    (lambda: WindowGainOptions(range=(0.0, 2.0)), "qnilc.window-gains.range"),
    (lambda: WindowGainOptions(range=(2.0, 0.5)), "qnilc.window-gains.range"),          # lo > hi
    (lambda: WindowGainOptions(first_range=(0.5, 0.9)), "qnilc.window-gains.first_range"),
    (lambda: NonlinearityGateOptions(threshold=1.5), "qnilc.nonlinearity-gate.threshold"),
    (lambda: NonlinearityGateOptions(threshold=float("nan")), "qnilc.nonlinearity-gate.threshold"),
    (lambda: NonlinearityGateOptions(tangent_range=(1.1, 1.25)), "qnilc.nonlinearity-gate.tangent_range"),
    (lambda: ChannelGainOptions(range=(0.5, 0.8)), "qnilc.channel-gains.range"),
    (lambda: ChannelGainOptions(coherence=1.2), "qnilc.channel-gains.coherence"),
    (lambda: BandChannelGainOptions(range=(-1.0, 2.0)), "qnilc.band-channel-gains.range"),
    (lambda: ContactOptions(threshold=1.0), "qnilc.contact-windows.threshold"),
    (lambda: ContactOptions(max_share=0.0), "qnilc.contact-windows.max_share"),
    (lambda: ContactOptions(max_scale=0.5), "qnilc.contact-windows.max_scale"),
    (lambda: InitialShapeOptions(share=1.5), "qnilc.initial-shape.share"),
    (lambda: InitialShapeOptions(share=0.0), "qnilc.initial-shape.share"),
    (lambda: BandGainOptions(fallback_gain=3.0), "qnilc.gains.band.fallback_gain"),
    (lambda: BandGainOptions(fallback_gain=-0.1), "qnilc.gains.band.fallback_gain"),
    (lambda: BandGainOptions(fallback_gain=0.5, coherence_trust=(0.6, 0.3)), "qnilc.gains.band.coherence_trust"),
    (lambda: BandGainOptions(fallback_gain=0.5, coherence_trust=(0.5,)), "qnilc.gains.band.coherence_trust"),
    (lambda: BandGainOptions(bands_per_decade=0.0), "qnilc.gains.band.bands_per_decade"),
    (lambda: WindowGainOptions(window_periods=0.0), "qnilc.window-gains.window_periods"),
    (lambda: ContactOptions(window_periods=-1.0), "qnilc.contact-windows.window_periods"),
    (lambda: DriftOptions(max_rate=0.001), "qnilc.drift.max_rate"),
    (lambda: DriftOptions(spread=0.5), "qnilc.drift.spread"),
    (lambda: BandGainOptions(initial_trust=1.5), "qnilc.gains.band.initial_trust"),
    (lambda: GlobalGainOptions(initial_overshoot=0.5), "qnilc.gains.global.initial_overshoot"),
    (lambda: GlobalGainOptions(max_gain=0.0), "qnilc.gains.global.max_gain"),
    (lambda: SafeguardOptions(max_halvings=-1), "qnilc.safeguard.max_halvings"),
    (lambda: ScheduleOptions(step=0.0), "step"),
    (lambda: ScheduleOptions(estimating="sometimes"), "qnilc.schedule.estimating"),
])
def test_a_bad_value_is_refused_in_one_line_naming_the_field(make, field):
    with pytest.raises(CampaignError) as exc:
        make()
    text = str(exc.value)
    assert text.startswith(field + ":") and "\n" not in text, text


def _refused(options_maker, field: str) -> None:
    with pytest.raises(CampaignError) as exc:
        options_maker()
    text = str(exc.value)
    assert text.startswith(field + ":") and "\n" not in text, text


def test_a_shaper_that_needs_band_gains_is_refused_without_them():
    for part in (ContactOptions(), InitialShapeOptions()):
        _refused(lambda: replace(DEFAULT, gains=GlobalGainOptions(), shapers=(part,)), f"qnilc.{part.part}")


def test_a_shaper_that_needs_the_initial_estimate_is_refused_without_it():
    schedule = replace(DEFAULT.schedule, initial_estimate=False)
    for part in (InitialShapeOptions(), NonlinearityGateOptions()):
        _refused(lambda: replace(DEFAULT, schedule=schedule, gains=replace(DEFAULT.gains, initial_trust=1.0),
                                 shapers=(part,)), f"qnilc.{part.part}")


def test_a_shaper_that_needs_another_part_is_refused_without_it_or_before_it():
    _refused(lambda: replace(DEFAULT, shapers=(WindowGainOptions(),)), "qnilc.window-gains")       # no gate
    _refused(lambda: replace(DEFAULT, shapers=(NonlinearityGateOptions(), ChannelGainOptions())),
             "qnilc.channel-gains")                                                                # no window gains
    _refused(lambda: replace(DEFAULT, shapers=(NonlinearityGateOptions(), ChannelGainOptions(), WindowGainOptions())),
             "qnilc.channel-gains")                                                                # before them
    _refused(lambda: replace(DEFAULT, shapers=(BandChannelGainOptions(),)), "qnilc.band-channel-gains")


def test_a_shaper_given_twice_is_refused():
    _refused(lambda: replace(DEFAULT, shapers=DEFAULT.shapers + (ContactOptions(),)), "qnilc.contact-windows")


def test_the_coherence_shrink_without_a_fallback_gain_is_refused():
    _refused(lambda: BandGainOptions(coherence_shrink=True, fallback_gain=0.0), "qnilc.gains.band.coherence_shrink")


def test_backtracking_without_the_safeguard_is_refused():
    _refused(lambda: SafeguardOptions(enabled=False, backtrack=True), "qnilc.safeguard.backtrack")


def test_a_first_step_trust_without_the_initial_estimate_is_refused():
    _refused(lambda: replace(QNILC_PRESETS["safe"], gains=GlobalGainOptions(initial_trust=0.5)),
             "qnilc.gains.initial_trust")


def test_something_that_is_not_a_part_is_refused():
    _refused(lambda: replace(DEFAULT, shapers=("contact",)), "qnilc.shapers")
    _refused(lambda: replace(DEFAULT, safeguard=True), "qnilc.safeguard")
    _refused(lambda: replace(DEFAULT, gains={"rule": "band"}), "qnilc.gains")


def test_a_refused_combination_stops_the_campaign_config_too():
    with pytest.raises(CampaignError, match="qnilc.window-gains: needs"):
        CampaignConfig(qnilc=replace(DEFAULT, shapers=(WindowGainOptions(),)))


def test_without_a_part_also_drops_the_parts_that_need_it():
    parts = [s.part for s in DEFAULT.without("window-gains").shapers]
    assert "window-gains" not in parts and "channel-gains" not in parts and "band-channel-gains" in parts
    assert [s.part for s in DEFAULT.without("nonlinearity-gate").shapers] == ["initial-shape", "contact-windows"]


@pytest.mark.parametrize("name", list(QNILC_PRESETS))
def test_every_preset_round_trips_through_its_plain_form(name):
    opt = QNILC_PRESETS[name]
    assert QnilcOptions.from_dict(opt.as_dict()) == opt
    cfg = CampaignConfig(qnilc=opt)
    assert CampaignConfig.from_dict(cfg.as_dict()) == cfg


def test_a_plain_form_that_is_not_a_method_is_refused_in_one_line():
    bad = DEFAULT.as_dict()
    bad["shapers"][0]["nonsense"] = 1
    with pytest.raises(CampaignError, match="qnilc: not a QNILC method"):
        QnilcOptions.from_dict(bad)
    bad = DEFAULT.as_dict()
    bad["shapers"][0]["part"] = "secant"
    with pytest.raises(CampaignError, match="qnilc: not a QNILC method"):
        QnilcOptions.from_dict(bad)


def test_the_default_is_the_documented_list_of_parts():
    assert [s.part for s in DEFAULT.shapers] == ["initial-shape", "nonlinearity-gate", "window-gains",
                                                 "channel-gains", "band-channel-gains", "contact-windows", "drift"]
    assert set(SHAPERS) == {s.part for s in DEFAULT.shapers}
    assert isinstance(DEFAULT.gains, BandGainOptions) and DEFAULT.model.broyden is False
    assert DEFAULT.safeguard.backtrack and DEFAULT.schedule.initial_estimate
    assert set(QNILC_PRESETS) == {"paper", "safe", "adaptive", "fast", "complex-band"}
