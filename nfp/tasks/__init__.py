"""Built-in tasks (``task=NAME``), registered in the ``task`` registry on import."""

from nfp.tasks import demo, evaluate, experiment, list_plugins, render, train  # noqa: F401
