"""`cfrs.policies`: the kinds are asked in order, and a kind reads its own settings."""

import pytest

from cfrs.configuration import ConfigError
from cfrs.policies import (
    KINDS,
    PolicyKind,
    PolicySettings,
    PolicySetup,
    kind_of,
    policy_setup,
    register_kind,
)
from cfrs.policies.builtin import ZeroPolicy


def _settings(**changes) -> PolicySettings:
    return PolicySettings(env_id="cfrs/TextileReach-v0", make_env=lambda n: f"env{n}", **changes)


def test_every_name_finds_its_kind(tmp_path):
    assert [k.name for k in KINDS][-2:] == ["ompl", "builtin"]
    assert kind_of("scripted").name == "builtin" and not kind_of("scripted").trained
    assert kind_of("ompl").name == "ompl"
    assert kind_of("chain:a,b,c").name == "chain" and kind_of("chain:a,b,c").trained
    assert kind_of(str(tmp_path)).name == "run"  # a folder (a run's model is read on build)
    assert kind_of("no-such-policy") is None
    with pytest.raises(ConfigError, match="unknown policy"):
        policy_setup("no-such-policy", _settings())


def test_a_builtin_runs_in_the_callers_env():
    setup = policy_setup("zero", _settings())
    assert setup.make_env(3) == "env3" and setup.env_id == "cfrs/TextileReach-v0"
    assert setup.trained == ()


def test_a_registered_kind_reads_its_own_settings(monkeypatch):
    monkeypatch.setattr("cfrs.policies.registry.KINDS", list(KINDS))
    seen = {}

    def build(policy: str, settings: PolicySettings) -> PolicySetup:
        seen["budget"] = settings.planning_time
        return PolicySetup(settings.make_env, lambda env, seed: ZeroPolicy(env), "x")

    register_kind(PolicyKind("budgeted", lambda p: p.startswith("budget:"), build))
    setup = policy_setup("budget:1", _settings(planning_time=2.5))
    assert seen == {"budget": 2.5} and setup.env_id == "x"
    with pytest.raises(ValueError, match="already registered"):
        register_kind(PolicyKind("budgeted", bool, build))


def test_the_chain_checks_its_runs_before_any_episode():
    with pytest.raises(ConfigError, match="three run folders"):
        kind_of("chain:a,b").check("chain:a,b", _settings())
