"""The models: residual-VQ tokenizer, GPT, heads and the VQ-BeT policy."""
