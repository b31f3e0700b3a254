# expect: fleet.count
