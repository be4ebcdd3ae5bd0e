"""accplat: reproduce and extend L. C. Davis, "Nonlinear dynamics of autonomous vehicles with limits on acceleration".

The Python API (accplat.api, docs/api.md) is re-exported here and loaded on first use, so `import accplat` stays
cheap: `accplat.run("fig03").table`, `accplat.load(...)`, `accplat.Result`, `accplat.Trajectory`,
`accplat.ConfigError`. `api.simulate` and `api.stability` are reached as `accplat.api.simulate` and
`accplat.api.stability`: the names `accplat.simulate` and `accplat.stability` are the numeric modules.
"""

__version__ = "0.1.0"

_API = ("run", "load", "Result", "Trajectory", "ConfigError", "dotted")


def __getattr__(name):
    """The API's names (and `accplat.api` itself), imported when first asked for."""
    if name in _API or name == "api":
        import importlib

        api = importlib.import_module(".api", __name__)
        return api if name == "api" else getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    """The module's names plus the API's."""
    return sorted({*globals(), *_API, "api"})
