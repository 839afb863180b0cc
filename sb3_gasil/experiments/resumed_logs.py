"""SB3's log outputs carried on by a resumed run: one ``progress.csv`` and TensorBoard curves without repeats.

SB3's ``configure`` opens ``progress.csv`` afresh (truncating it), and a killed run's TensorBoard events go on past
the step a resume starts from. :func:`kept_rows` reads the rows up to the resume step *before* the logger is
made; :func:`continue_logs` then writes them back through the new CSV output (so that its header and the new
rows' columns agree, SB3 widening the file when new columns come) and marks the resume step in the TensorBoard
events, so that TensorBoard drops what the killed run wrote after it (its purge-on-restart rule).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Optional, Union

from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat

STEP_KEY = "time/total_timesteps"


def kept_rows(path: Union[str, Path], step: int) -> Optional[tuple[list[str], list[list[str]]]]:
    """The header and the rows of ``path`` logged at ``step`` or before, or ``None`` where there is no file.

    A last line with no line end (cut off by a kill while it was written), a row whose fields do not match the
    header, or one whose step cannot be read, is dropped.
    """
    path = Path(path)
    if not path.is_file():
        return None
    text = path.read_text()
    rows = list(csv.reader(text.splitlines(keepends=True)))
    if rows and not text.endswith("\n"):
        rows = rows[:-1]
    if not rows:
        return None
    header, body = rows[0], rows[1:]
    if STEP_KEY not in header:
        return header, []
    at = header.index(STEP_KEY)
    kept = []
    for row in body:
        if len(row) != len(header):
            continue
        try:
            logged = float(row[at])
        except ValueError:
            continue
        if logged <= step:
            kept.append(row)
    return header, kept


def continue_logs(logger: Logger, rows: Optional[tuple[list[str], list[list[str]]]], step: int) -> None:
    """Give a new logger the run's earlier rows (:func:`kept_rows`) and mark ``step`` in its TensorBoard events."""
    for fmt in logger.output_formats:
        if isinstance(fmt, CSVOutputFormat) and rows is not None:
            header, body = rows
            writer = csv.writer(fmt.file, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(body)
            fmt.file.flush()
            fmt.keys = list(header)
        elif isinstance(fmt, TensorBoardOutputFormat):
            from tensorboard.compat.proto.event_pb2 import Event, SessionLog

            # TensorBoard discards the earlier events at this step and after, as for SummaryWriter(purge_step=).
            fmt.writer._get_file_writer().add_event(Event(step=step + 1, session_log=SessionLog(status=SessionLog.START)))
            fmt.writer.flush()
