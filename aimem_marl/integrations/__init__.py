"""Adapters to other libraries' trainers; each imports its library only when it is imported.

* :mod:`aimem_marl.integrations.benchmarl`: the BenchMARL task for ``aimem/RodBearing-v0``
  (needs the ``benchmarl`` extra: ``pip install -c constraints.txt '.[benchmarl]'``).
"""
