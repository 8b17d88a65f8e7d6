"""Analysis of runs and sweeps: statistics over seeds (:mod:`~agents.analysis.stats`), sweep
reports (:mod:`~agents.analysis.report`), the LipsNet actors' K over training
(:mod:`~agents.analysis.k_traces`), and the LipsNet paper's tables and figures from sweep
directories and run directories (:mod:`~agents.analysis.paper_tables`,
:mod:`~agents.analysis.paper_figures`)."""
