"""Baselines on the same env and evaluation as NetAIF. From a script: `from baselines import train`."""


def __getattr__(name):
    if name == "train":
        from baselines.api import train
        return train
    raise AttributeError(f"module 'baselines' has no attribute {name!r}")
