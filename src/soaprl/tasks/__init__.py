"""The built-in tasks, one package each; every one registers through the ``soaprl.tasks`` entry points.

The core never imports these packages: it finds them through the same seam a user's task
uses (:func:`soaprl.register_task` or an entry point in ``pyproject.toml``).
"""
