# @package _global_
hr: 384
sr_in: 96
steps: 20000
num: 2000
