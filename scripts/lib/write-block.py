"""Write BODY into FILE between its `<!-- NAME: begin -->` and
`<!-- NAME: end -->` markers (the figures a script prints, kept in a
README): python3 scripts/lib/write-block.py FILE NAME BODY."""
import os
import sys

path, name, body = sys.argv[1:4]
text = open(path).read()
begin, end = f"<!-- {name}: begin -->", f"<!-- {name}: end -->"
if begin not in text or end not in text:
    sys.exit(f"{path} has no {begin} ... {end} block to write into")
head, rest = text.split(begin, 1)
_, tail = rest.split(end, 1)
with open(path + ".tmp", "w") as f:
    f.write(f"{head}{begin}\n{body}\n{end}{tail}")
os.replace(path + ".tmp", path)
