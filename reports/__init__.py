"""Reports of a run: the self-contained HTML page (:mod:`reports.html`), its Plotly figures
(:mod:`reports.plots`) and the ``report`` / ``check`` sub-commands (:mod:`reports.cli`)."""
