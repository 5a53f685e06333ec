"""What the commands write: files (atomic), figures, the text summary. Not RT-safe.

    files    timeseries.csv, strict JSON, atomic writes, summary.json last (write_outputs), the output folder
    figures  a headless matplotlib figure, ``save`` (atomic, reproducible bytes), the panels of a run
    text     the text summary of a run (``format_summary``) and the number format it uses
    run      what ``drsc simulate --out`` (and ``drsc hil run --out``) writes for one run

Below everything that writes files (drsc_rt.reproduce, drsc_rt.study, hil.output, drsc_rt.export.bundle);
it imports nothing above drsc_rt.simulation.
"""
