"""The SB3 logger of a training run: ``progress.csv`` continued on resume, and TensorBoard."""

from __future__ import annotations

import os
from pathlib import Path

from stable_baselines3.common.logger import CSVOutputFormat, Logger, make_output_format


class ResumingCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV output, continuing an existing file: a resumed run keeps the rows before it."""

    def __init__(self, filename: str):
        path = Path(filename)
        if not path.is_file() or path.stat().st_size == 0:
            super().__init__(filename)
            return
        self.file = open(
            filename, "r+"
        )  # read and write without truncating: SB3 rewrites the header in place
        header = self.file.readline().rstrip("\n")
        self.keys = header.split(",") if header else []
        self.separator, self.quotechar = ",", '"'
        self.file.seek(0, os.SEEK_END)


def run_logger(folder: Path) -> Logger:
    """The run's logger writing ``progress.csv`` (appended to on resume) and TensorBoard files into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    csv_format = ResumingCSVOutputFormat(str(folder / "progress.csv"))
    return Logger(
        folder=str(folder), output_formats=[csv_format, make_output_format("tensorboard", str(folder))]
    )
