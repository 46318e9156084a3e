"""``python -m dhp_torch.report``: see :mod:`dhp_torch.report.cli`."""

from __future__ import annotations

from dhp_torch.report.cli import main

raise SystemExit(main())
