"""The recorder: the run file format, its writer process and its reader.

- :mod:`.runfile`: the file layout and :class:`RunFileWriter` (crash-safe appends under SWMR);
- :mod:`.writer`: :func:`writer_main`, the body of the writer process that drains the loop's ring;
- :mod:`.reader`: :func:`open_run`, reading a run file back (finished or left by a crash);
- :mod:`.info`: ``ieap-rt info RUN.h5``.

The layout is documented in docs/runfile.md.
"""

from .reader import Column, Run, open_run
from .runfile import RunFileWriter, run_file_path
from .writer import writer_main

__all__ = ["open_run", "Run", "Column", "RunFileWriter", "run_file_path", "writer_main"]
