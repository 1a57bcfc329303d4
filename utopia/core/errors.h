// Error types. Library code throws; only the CLI maps them to exit codes:
// UserError (bad config, arguments, checkpoint, action) -> 2, Interrupted -> 130,
// anything else -> 1.
#pragma once

#include <stdexcept>
#include <string>

namespace utopia {

// Bad input from the user: the message is one clear sentence first, detail after.
class UserError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A wrong experiment file, --set override or command-line value.
class ConfigError : public UserError {
 public:
  using UserError::UserError;
};

// A checkpoint that is missing, truncated, corrupted or does not match the run.
class CheckpointError : public UserError {
 public:
  using UserError::UserError;
};

// An action an environment cannot take (out of range, unavailable, wrong count).
class InvalidActionError : public UserError {
 public:
  using UserError::UserError;
};

// Work stopped by SIGINT/SIGTERM before it finished (the CLI exits 130).
class Interrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace utopia
