"""Stage 3, the lines: histogram + sliding windows and the band search (``search``), the
polynomial fits (``fit``), one frame's measurement (``detect``), and the lines of the
neighbouring lanes (``neighbours``)."""
