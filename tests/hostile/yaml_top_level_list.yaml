# expect: (top level)
- name: x
- fleet: {count: 2}
