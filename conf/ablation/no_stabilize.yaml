# @package _global_
# 4.3's ablation: without 3.2.1's stable Q for unexecuted actions
loss: {stabilize: false}
