// Precompiled header shared by the LibTorch-heavy targets.
#pragma once
#include <torch/torch.h>
