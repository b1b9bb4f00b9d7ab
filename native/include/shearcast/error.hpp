// SPDX-License-Identifier: BSD-3-Clause
// The native mirror of shearcast.errors: one C++ type per Python leaf. The core throws
// these (never exits, never aborts); bindings/errors.cpp translates each to its Python
// class. Messages name the argument and its value, never a source path.
#pragma once

#include <stdexcept>
#include <string>

namespace shearcast {

// Base of every error the core raises on purpose (Python: ShearcastError).
class Error : public std::runtime_error {
  public:
    using std::runtime_error::runtime_error;
};

// An option outside its domain (Python: ParameterError, a ValueError).
class ParameterError : public Error {
  public:
    using Error::Error;
};

// A volume or its geometry is unusable (Python: VolumeError, a ValueError).
class VolumeError : public Error {
  public:
    using Error::Error;
};

// An allocation would exceed the memory budget (Python: MemoryBudgetError).
class MemoryBudgetError : public Error {
  public:
    using Error::Error;
};

// Any other failure inside a renderer (Python: RenderError, a RuntimeError).
class RenderError : public Error {
  public:
    using Error::Error;
};

}  // namespace shearcast
