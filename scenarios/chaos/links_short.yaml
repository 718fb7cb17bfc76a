name: chaos_links
description: F2 under CPFL, 10 s, with link faults (G5's WAN down, loss on G6/G7, PMU jitter), for chaos trials
plant:
  horizon: 10.0
grid:
  fault: F2
deployment:
  default: cpfl
network:
  - {kind: link_down, link: "G5<->center", window: [1.0, 4.0]}
  - {kind: loss, link: "G[67]<->center", p: 0.3}
  - {kind: jitter, link: "*->center", steps: 2}
