"""autochem's contract: every message type and the one table of key expressions.

Import message types from their module (``schemas.base``, ``schemas.sim``, ...) and look keys up
in ``schemas.table.TABLE``. ``python -m schemas`` prints the table; ``python -m schemas export DIR``
writes one JSON Schema per message type.
"""
