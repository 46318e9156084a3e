"""A benchmark suite of plants beyond the paper's examples (issue 35): ``python -m dhp_torch.benchmarks``.

- :mod:`~dhp_torch.benchmarks.plants`: the plants, their claims, and the fixed split into
  :data:`~dhp_torch.benchmarks.plants.DEVELOPMENT` and :data:`~dhp_torch.benchmarks.plants.HELD_OUT`;
- :mod:`~dhp_torch.benchmarks.dynamics`: their nonlinear terms f, at module level;
- :mod:`~dhp_torch.benchmarks.fresh`: plants drawn at random from a seeded generator (``half=fresh``),
  each group reported at the default of its day;
- :mod:`~dhp_torch.benchmarks.suite`: one (plant, seed, settings) cell and the plant's references;
- :mod:`~dhp_torch.benchmarks.table`: the table and the issue's target check.
"""
