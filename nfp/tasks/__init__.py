"""Built-in tasks (``task=NAME``), registered in the ``task`` registry on import."""

from nfp.tasks import (  # noqa: F401
    aggregate,
    demo,
    evaluate,
    experiment,
    list_plugins,
    render,
    train,
)
