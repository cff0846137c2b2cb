# Stateful distribution over two workers on other robots (start `dgmap worker` there first).
particles: 90
mode: stateful
workers: [tcp://127.0.0.1:5601, tcp://127.0.0.1:5602]
split: auto
