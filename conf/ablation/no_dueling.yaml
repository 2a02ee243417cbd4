# @package _global_
# 4.3's ablation: a plain Q(s, a) MLP instead of the dueling head
network: {dueling: false}
