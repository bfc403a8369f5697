"""The run loop: one tick loop for every condition, over a robot-cell interface.

- :mod:`.cell`: :class:`~.cell.RobotCell`, what the loop needs of a robot (the pybullet
  cell is one implementation, :class:`~.cell.TrackedHand` another, a fake in the tests a
  third);
- :mod:`.context`: :class:`~.context.RunContext`, what a run is made of (model, surface,
  control period, options);
- :mod:`.loop`: :class:`~.loop.RunLoop`, input source -> condition -> robot cell ->
  scores -> logger, one :meth:`~.loop.RunLoop.step` a tick;
- :mod:`.scores`: the task's quality scores fed from the loop;
- :mod:`.record`: how a run ends (:class:`~.record.Outcome`), its summary and record.

Conditions are strategies (:mod:`csa_cli.conditions`); ``csa run`` (:mod:`csa_cli.run`)
puts the pieces together.
"""
