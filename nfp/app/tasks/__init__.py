"""Built-in tasks (``task=NAME``), registered in the ``task`` registry on import."""

from nfp.app.tasks import (  # noqa: F401
    aggregate,
    bench,
    demo,
    evaluate,
    experiment,
    infer,
    list_plugins,
    plan,
    register,
    render,
    train,
)
