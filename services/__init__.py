"""autochem's processes. Each sub-package is one service; ``runtime`` is the bus layer they share.

``python -m services up`` starts the whole system from ``compose.yaml`` as local processes.
"""
