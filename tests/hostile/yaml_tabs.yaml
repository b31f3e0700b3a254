# expect: -
name: x
fleet:
	count: 2
