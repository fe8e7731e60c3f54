"""The application layer: the composition root and the command-line commands.

Only this layer turns a :class:`~cableloop.config.Config` into objects (the
``Mechanism``, the control period, node ids, faults) and hands each component
the sections and objects it needs.
"""
