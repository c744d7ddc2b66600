"""``simval bench effects``: every variant switches exactly its effect on, at distinct severities, on the sequence's
own sensors; the last one switches every effect on."""

from simval.bench.effects import variants
from simval.sensors.rig import SensorRigConfig


def test_each_variant_switches_on_its_own_effect():
    base = SensorRigConfig()
    seen = set()
    vs = variants()
    for v in vs[:-1]:
        rig = v.apply(base)
        on = rig.effects_on()
        assert len(on) == 1, (v.name, on)
        assert rig.without_effects() == base  # nothing else of the rig changed
        seen.add((v.name, v.severity))
        assert rig != base
    assert len(seen) == len(vs) - 1  # no two variants alike
    every = vs[-1].apply(base).effects_on()
    assert len(every) >= 10 and set(every) >= {o for v in vs[:-1] for o in v.apply(base).effects_on()}
    # one default-severity variant per effect, and 'every effect' is all of them
    from simval.bench.effects import default_variants
    from simval.bench.sensors import effect_configs

    defaults = default_variants(vs)
    assert len({v.name for v in defaults}) == len(defaults) == len({v.name for v in vs[:-1]})
    rows = effect_configs(base)
    assert [r[1] for r in rows[:-1]] == [v.apply(base) for v in defaults] and rows[-1][1] == vs[-1].apply(base)
    # severities differ: the strong setting is a different config from the default one
    by_name = {}
    for v in vs[:-1]:
        by_name.setdefault(v.name, []).append(v.apply(base))
    assert all(len(set(map(repr, c))) == len(c) for c in by_name.values())
