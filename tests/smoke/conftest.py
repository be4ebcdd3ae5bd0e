import pytest

from accplat import claims, config, experiments, store


@pytest.fixture(scope="session")
def figure_table(shipped_results):
    """Run a shipped experiment once per session (optionally with overrides) into `shipped_results` (tests/conftest.py),
    plot it; return (table, meta, figure)."""
    results = shipped_results
    cache = {}

    def get(name, *overrides):
        key = (name, overrides)
        if key not in cache:
            try:
                exp = experiments.load_experiment(name, list(overrides))
            except config.NeedsData as e:  # a measured file not in the data directory here
                pytest.skip(f"{name}: {e}")
            res = experiments.run(exp, results)
            cache[key] = (*store.read_table(res.path), experiments.plot(exp, results)[0])
        return cache[key]

    return get


def claim(name: str, table, meta) -> dict:
    """The manifest's verdict on a stored table: the figure's assertion, written once in accplat.claims."""
    return claims.verdict(name, config.from_dict(meta["config"]), table, meta)
