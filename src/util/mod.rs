//! General helpers with no knowledge of the task: atomic file writes ([`fs`]), child processes that
//! die with their parent ([`process`]), and the machine description plots and logs carry
//! ([`machine`]).

pub mod fs;
pub mod machine;
pub mod process;
