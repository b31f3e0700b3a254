# expect: (top level)
just a string
