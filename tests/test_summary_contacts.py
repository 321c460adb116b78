"""The summary names the contacts of the record's scenario (any number, any fingertip)."""

from __future__ import annotations

from wbqp.scenario import load_scenario
from wbqp.simulation import prepare_run, simulate
from wbqp.summary import format_summary, summarize


def test_the_summary_counts_and_names_the_scenarios_contacts():
    scenario = load_scenario("object_exchange")
    controller, plant, _ = prepare_run(scenario)
    record = simulate(scenario, controller, plant, 0.01, progress=False)
    summary = summarize(record)
    assert summary.contact_names == ("tip_1", "tip_2", "tip_3", "tip_4")
    text = format_summary(summary, "t")
    assert "force closure eps_f (4 contacts, min)" in text
    assert "contacts active at the end                  tip_1, tip_2" in text
    record.meta["parameters"] = {}  # a record without its scenario's contacts
    names = summarize(record).contact_names
    assert names == ("contact 1", "contact 2", "contact 3", "contact 4")
