"""``ieap-rt report``: the paper's metrics and figures from run files (see :mod:`.command`)."""

from .command import analyze_file, format_runs, report_command
from .figures import write_figures

__all__ = ["analyze_file", "format_runs", "report_command", "write_figures"]
