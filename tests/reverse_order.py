"""A pytest plugin that runs the collected tests in reverse order, to show the
suite does not depend on its order (issue 8).  From the repository root:

    PYTHONPATH=tests .venv/bin/python -m pytest -q tests -p reverse_order

(pytest-randomly, ``-p randomly --randomly-seed=N``, shuffles instead.)
"""


def pytest_collection_modifyitems(session, config, items):
    items.reverse()
