"""Evaluation: episodes -> the paper's metrics -> reports, and the generated ``docs/results.md``.

One concern per module:

- :mod:`~hybridnav.evaluation.runner`: seeds (``EVAL_SEED_BASE`` + seed + i), the learned slot's
  policy (``PolicySource``), ``play_episode`` / ``run_episodes`` / ``evaluate`` -> ``Evaluation``;
- :mod:`~hybridnav.evaluation.statistics`: ``summarize`` (the metrics), ``compare_paths``, the paired
  bootstrap intervals between two runs on the same seeds;
- :mod:`~hybridnav.evaluation.reports`: a run's JSON / Markdown / PNG, the table cell formats;
- :mod:`~hybridnav.evaluation.store`: ``RunStore`` (a document's runs on disk, read back by
  ``--resume`` when ``behaviour_key`` matches), ``git_revision``;
- :mod:`~hybridnav.evaluation.paper`: the paper's tables and ``paper_report`` (``docs/results.md``,
  whole or some tables' sections).

Every name is re-exported here: ``from hybridnav.evaluation import X`` is the public way in.
"""

from hybridnav.evaluation.beyond import (
    BEYOND_NAMES,
    BEYOND_PATH,
    BEYOND_TABLES,
    BeyondRow,
    beyond_command,
    beyond_report,
    beyond_rows,
    beyond_table_keys,
    read_beyond_sections,
    render_beyond_document,
)
from hybridnav.evaluation.paper import (
    MARKER,
    PAPER_TABLES,
    RESULTS_PATH,
    SEARCH_NOTE,
    SEARCH_TABLES,
    SWEEP_ROW,
    TABLE_NAMES,
    PaperRow,
    Section,
    learned_slot_note,
    marker_line,
    paper_command,
    paper_report,
    paper_rows,
    paper_training_cycles,
    read_sections,
    render_document,
    render_section,
    scenario_settings,
    table_keys,
)
from hybridnav.evaluation.reports import (
    REPORTS_DIR,
    decimal,
    markdown_table,
    percent,
    plot_evaluation,
    report_stem,
    write_reports,
)
from hybridnav.evaluation.runner import (
    EVAL_SEED_BASE,
    GREEDY_LABEL,
    Evaluation,
    PolicySource,
    assemble,
    episode_seeds,
    eval_command,
    evaluate,
    play_episode,
    run_episodes,
)
from hybridnav.evaluation.statistics import (
    BOOTSTRAP_LEVEL,
    BOOTSTRAP_RESAMPLES,
    LEARNED_MODES,
    PHASE_KEYS,
    PUBLIC_KEYS,
    compare_paths,
    paired_difference_interval,
    paired_ratio_interval,
    summarize,
)
from hybridnav.evaluation.store import (
    KEY_PACKAGES,
    REPO_ROOT,
    RunRequest,
    RunStore,
    behaviour_key,
    git_revision,
    load_run,
)

__all__ = [
    "BEYOND_NAMES", "BEYOND_PATH", "BEYOND_TABLES", "BeyondRow", "beyond_command", "beyond_report", "beyond_rows",
    "beyond_table_keys", "marker_line", "read_beyond_sections", "render_beyond_document", "scenario_settings",
    "BOOTSTRAP_LEVEL", "BOOTSTRAP_RESAMPLES", "EVAL_SEED_BASE", "GREEDY_LABEL", "KEY_PACKAGES", "LEARNED_MODES",
    "MARKER",
    "PAPER_TABLES", "PHASE_KEYS", "PUBLIC_KEYS", "REPO_ROOT", "REPORTS_DIR", "RESULTS_PATH", "SEARCH_NOTE",
    "SEARCH_TABLES", "SWEEP_ROW", "TABLE_NAMES", "Evaluation", "PaperRow", "PolicySource", "RunRequest", "RunStore",
    "Section", "assemble", "behaviour_key", "compare_paths", "decimal", "episode_seeds", "eval_command", "evaluate",
    "git_revision", "learned_slot_note", "load_run", "markdown_table", "paired_difference_interval",
    "paired_ratio_interval", "paper_command", "paper_report", "paper_rows", "paper_training_cycles", "percent",
    "play_episode", "plot_evaluation", "read_sections", "render_document", "render_section", "report_stem",
    "run_episodes", "summarize", "table_keys", "write_reports",
]
