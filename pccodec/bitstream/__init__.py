"""The .spc container: identifiers, byte-level reader/writer, chunks and header syntax."""
