//! The joint bus: the newest joint state in, one command out (LoLA on the NAO).

use core::fmt::Debug;
use grab_core::robot::{JointCommand, JointState};

/// What kind of bus failure happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No state arrived within the bus's timeout.
    Timeout,
    /// The newest state is not newer than the one read before.
    Stale,
    /// The link to the robot is down (it may come back: reconnect).
    Disconnected,
    /// A message could not be decoded or encoded.
    Protocol,
    /// Something else.
    Other,
}

/// A bus error that says what kind it is.
pub trait Error: Debug {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// A joint bus.
///
/// [`read_state`](JointBus::read_state) waits for (or takes) the newest complete state; a state that
/// is not newer than the previous one is [`ErrorKind::Stale`]. On LoLA each state must be answered by
/// exactly one [`write_command`](JointBus::write_command).
///
/// ```
/// use grab_hal::bus::{ErrorKind, JointBus};
/// use grab_core::robot::{JointCommand, JointState};
///
/// /// A robot that does whatever it is told, instantly.
/// struct Obedient(JointState);
/// impl JointBus for Obedient {
///     type Error = ErrorKind;
///     fn read_state(&mut self) -> Result<JointState, ErrorKind> {
///         self.0.time = self.0.time.add_micros(12_000);
///         Ok(self.0)
///     }
///     fn write_command(&mut self, cmd: &JointCommand) -> Result<(), ErrorKind> {
///         self.0.position = cmd.position;
///         Ok(())
///     }
/// }
/// let mut bus = Obedient(JointState::zeroed());
/// let s = bus.read_state().unwrap();
/// bus.write_command(&JointCommand::hold(&s, 1.0)).unwrap();
/// ```
pub trait JointBus {
    /// The error type.
    type Error: Error;

    /// The newest joint state.
    fn read_state(&mut self) -> Result<JointState, Self::Error>;

    /// Send one command.
    fn write_command(&mut self, command: &JointCommand) -> Result<(), Self::Error>;

    /// The command the bus sent on its own since this was last asked — because the controller's
    /// answer was late, or a state was bad — and so what the robot is heading to instead of the
    /// last written command; taken once. Buses that never substitute keep the default (`None`).
    fn take_substitute(&mut self) -> Option<JointCommand> {
        None
    }
}

impl<T: JointBus + ?Sized> JointBus for &mut T {
    type Error = T::Error;
    fn read_state(&mut self) -> Result<JointState, Self::Error> {
        T::read_state(self)
    }
    fn write_command(&mut self, command: &JointCommand) -> Result<(), Self::Error> {
        T::write_command(self, command)
    }
    fn take_substitute(&mut self) -> Option<JointCommand> {
        T::take_substitute(self)
    }
}
