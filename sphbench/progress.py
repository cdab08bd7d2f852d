"""Progress bars for a suite: one for the suite, one per running case (rich).

On a terminal the bars are live; otherwise (a log, CI) only the one line per
finished case is printed, so logs stay readable.
"""

from __future__ import annotations

import sys

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from sphbench.history import IN_PROCESS_CODE, case_key

_STYLE = {"passed": "green", "xfailed": "yellow", "failed": "bold red", "error": "bold red"}


def entry_line(entry: dict) -> str:
    """One plain line for a finished case."""
    if entry["status"] == "error" or "metrics" not in entry:
        detail = entry.get("reason", "")
    else:
        detail = "  ".join(f"{k} {v:.3e}" for k, v in entry["metrics"].items())
    code = entry.get("code", IN_PROCESS_CODE)
    name = entry["case"] + ("" if code == IN_PROCESS_CODE else f" ({code})")
    return (f"{name:<24}{entry['dim']}D  {entry['status']:<8}"
            f"{entry.get('unit_wall_time_s', entry['wall_time_s']):7.1f} s  {detail}")


class SuiteProgress:
    """Observer for :func:`sphbench.suite.run_suite`; use as a context manager."""

    def __init__(self, total: int, label: str = "suite", stream=None):
        self.console = Console(file=stream or sys.stdout, highlight=False)
        self.live = self.console.is_terminal
        self.progress = Progress(
            TextColumn("{task.description:<22}"), BarColumn(),
            TextColumn("{task.percentage:>5.1f}%"),
            TextColumn("{task.completed:.0f}/{task.total:.0f}", style="dim"),
            TimeElapsedColumn(), console=self.console, disable=not self.live)
        self.suite_task = self.progress.add_task(label, total=total)
        self.case_tasks: dict[str, int] = {}

    def __enter__(self):
        self.progress.start()
        return self

    def __exit__(self, *exc):
        self.progress.stop()
        return False

    def started(self, key: str) -> None:
        if key not in self.case_tasks:
            self.case_tasks[key] = self.progress.add_task(f"  {key}", total=100)

    def advanced(self, key: str, fraction: float) -> None:
        self.started(key)
        self.progress.update(self.case_tasks[key], completed=100 * fraction)

    def finished(self, entry: dict) -> None:
        task = self.case_tasks.pop(case_key(entry["case"], entry["dim"], entry.get("code")),
                                   None)
        if task is not None:
            self.progress.remove_task(task)
        self.progress.advance(self.suite_task)
        style = _STYLE.get(entry["status"], "")
        line = escape(entry_line(entry))
        if self.live:
            self.progress.console.print(f"[{style}]{line}[/]" if style else line)
        else:
            print(entry_line(entry), file=self.console.file, flush=True)
