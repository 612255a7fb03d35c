"""The commands of ``qr3d``: the one face of the library.

Each command is a module here with ``run(args) -> exit status`` and
``arguments(parser)``; COMMANDS names them.  Commands read input, run the
stages through `qr3d_slice.pipeline` (or a stage directly) and write
output; no stage package holds command-line code.  `qr3d_slice.cli.main`
parses the command line, imports only the command being run (a slow stage
does not slow down ``qr3d validate``) and maps every error family to its
exit status and message.
"""

# name -> (one-line help, module under qr3d_slice.commands)
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": ("check a part file and print a summary", "validate"),
    "profiles": ("list the bundled profiles, or show one resolved", "profiles"),
    "embed": ("groove the part's QR code into its surface", "embed"),
    "check": ("render the code as a camera sees it and decode it", "check"),
    "slice": ("embed, slice and write G-code", "slice"),
    "export": ("write the (embedded) solid as STL or 3MF", "export"),
    "print": ("embed, slice and stream to a printer", "print_part"),
    "stream": ("stream a G-code file to a printer", "stream"),
    "batch": ("one embedded, sliced, checked G-code per payload of a list", "batch"),
}
