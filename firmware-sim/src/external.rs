//! Your own controller in the loop (`--controller-cmd "CMD ARGS"`): a child process that speaks a
//! line protocol on its stdin / stdout.
//!
//! Each control step the simulator writes the observation as one line of comma-separated numbers
//! (Rust's shortest round-trip form, e.g. `0.125,-0.03,0,1.5`) to the process's stdin and reads
//! one line of `act_dim` comma-separated numbers from its stdout (spaces around a number are
//! allowed). Faults, each answered with NaN, which the firmware detects as `bad-main-action` and
//! answers with the fail-safe action `a_h = π_h(obs)`, and each counted by kind
//! ([`ProtocolFaults`]):
//! - **malformed**: the wrong number of values, or one that does not parse as a number;
//! - **non-finite**: NaN or ±Inf among them (`nan`, `inf`, or a number beyond f32's range);
//! - **timeout**: no line within the timeout (the first answer of a process gets an extra
//!   start-up allowance);
//! - **exited**: the process closed its stdout or died. That step is answered with NaN too, and
//!   then the run ends with an error naming the command and its exit status.
//!
//! Late answers: the protocol carries no tags, so after a timeout the controller *owes* one line.
//! Before it reads the answer to a new observation it discards as many lines as it is owed, so a
//! late answer is never taken for the next step's (exact as long as the process writes one line
//! per observation, which is the protocol). Writes go through a writer thread and reads through a
//! reader thread with a channel and `recv_timeout`, so a process that stops reading or writing
//! can never block the loop. The process's stderr is passed through. It is killed when the
//! controller is dropped, i.e. at the end of each episode: every episode is a fresh process,
//! so an episode's answers depend only on that episode (which `certify` needs: the same
//! episode runs with and without the shield).

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use shield_firmware::control::Controller;
use tasks::TaskSpec;

use crate::controllers::{ControllerFactory, HostController, ProtocolFaults};

/// Lines longer than this are malformed (they are still read to their end).
pub const MAX_LINE: usize = 64 * 1024;

/// How to start the controller process and how long to wait for it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExternalSpec {
    /// The command line as given (for messages).
    pub command: String,
    /// Program and arguments ([`split_command`] of `command`).
    pub argv: Vec<String>,
    /// Time allowed for each answer.
    pub timeout: Duration,
    /// Extra time allowed for a process's first answer (interpreter start-up, model loading).
    pub startup: Duration,
}

impl ExternalSpec {
    /// Parse `command` into program and arguments.
    ///
    /// # Errors
    /// An empty command or an unterminated quote.
    pub fn new(command: &str, timeout: Duration, startup: Duration) -> Result<Self, String> {
        let argv = split_command(command)?;
        if argv.is_empty() {
            return Err("--controller-cmd: empty command".into());
        }
        Ok(ExternalSpec {
            command: command.to_string(),
            argv,
            timeout,
            startup,
        })
    }
}

/// Split a command line into words, as a POSIX shell would without expansions: whitespace
/// separates words, `'...'` quotes literally, `"..."` quotes with `\"` and `\\` escapes, and a
/// backslash outside quotes escapes the next character. No globbing, variables or pipes (use
/// `sh -c '...'` for those).
///
/// # Errors
/// An unterminated quote or a trailing backslash.
pub fn split_command(s: &str) -> Result<Vec<String>, String> {
    let mut words = Vec::new();
    let mut cur = String::new();
    let mut in_word = false;
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        match c {
            c if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut cur));
                    in_word = false;
                }
            }
            '\'' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('\'') => break,
                        Some(c) => cur.push(c),
                        None => return Err(format!("command '{s}': unterminated ' quote")),
                    }
                }
            }
            '"' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => match chars.next() {
                            Some(c @ ('"' | '\\')) => cur.push(c),
                            Some(c) => {
                                cur.push('\\');
                                cur.push(c);
                            }
                            None => return Err(format!("command '{s}': unterminated \" quote")),
                        },
                        Some(c) => cur.push(c),
                        None => return Err(format!("command '{s}': unterminated \" quote")),
                    }
                }
            }
            '\\' => {
                in_word = true;
                match chars.next() {
                    Some(c) => cur.push(c),
                    None => return Err(format!("command '{s}': trailing backslash")),
                }
            }
            c => {
                in_word = true;
                cur.push(c);
            }
        }
    }
    if in_word {
        words.push(cur);
    }
    Ok(words)
}

/// What the reader thread saw.
enum Msg {
    /// One line, without its line ending; `true` when it was longer than [`MAX_LINE`].
    Line(String, bool),
    /// End of the process's stdout (or a read error, with its text).
    Eof(Option<String>),
}

/// Why one answer was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refused {
    Malformed,
    NonFinite,
}

/// Parse one answer line into `out` (exactly `out.len()` comma-separated numbers).
fn parse_answer(line: &str, out: &mut [f32]) -> Result<(), Refused> {
    let mut n = 0;
    for field in line.split(',') {
        let v: f32 = field.trim().parse().map_err(|_| Refused::Malformed)?;
        match out.get_mut(n) {
            Some(o) => *o = v,
            None => return Err(Refused::Malformed),
        }
        n += 1;
    }
    if n != out.len() {
        return Err(Refused::Malformed);
    }
    if out.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Refused::NonFinite)
    }
}

/// One observation as a protocol line (shortest round-trip decimal per value, newline-terminated).
pub fn observation_line(obs: &[f32]) -> String {
    let mut s = obs
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    s
}

/// A running controller process (one episode's).
pub struct ExternalController {
    command: String,
    child: Child,
    to_child: Option<Sender<String>>,
    from_child: Receiver<Msg>,
    timeout: Duration,
    startup: Duration,
    answered: bool,
    owed: usize,
    faults: ProtocolFaults,
    exited: Option<String>,
}

fn spawn_writer(mut stdin: ChildStdin) -> Sender<String> {
    let (tx, rx) = mpsc::channel::<String>();
    thread::spawn(move || {
        for line in rx {
            // A process that exited gives EPIPE here (Rust ignores SIGPIPE): stop writing; the
            // reader reports the exit.
            if stdin
                .write_all(line.as_bytes())
                .and_then(|()| stdin.flush())
                .is_err()
            {
                break;
            }
        }
    });
    tx
}

fn spawn_reader(stdout: impl Read + Send + 'static) -> Receiver<Msg> {
    let (tx, rx) = mpsc::channel::<Msg>();
    thread::spawn(move || {
        let mut r = BufReader::new(stdout);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf) {
                Ok(0) => {
                    let _ = tx.send(Msg::Eof(None));
                    break;
                }
                Ok(_) => {
                    while matches!(buf.last(), Some(b'\n' | b'\r')) {
                        buf.pop();
                    }
                    let long = buf.len() > MAX_LINE;
                    let line = String::from_utf8_lossy(&buf).into_owned();
                    if tx.send(Msg::Line(line, long)).is_err() {
                        break; // the controller is gone
                    }
                }
                Err(e) => {
                    let _ = tx.send(Msg::Eof(Some(e.to_string())));
                    break;
                }
            }
        }
    });
    rx
}

impl ExternalController {
    /// Start the process.
    ///
    /// # Errors
    /// A program that cannot be started (not found, not executable), naming the command.
    pub fn start(spec: &ExternalSpec) -> anyhow::Result<Self> {
        let (program, args) = spec
            .argv
            .split_first()
            .context("--controller-cmd: empty command")?;
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("controller \"{}\": cannot start", spec.command))?;
        let stdin = child.stdin.take().context("child stdin")?;
        let stdout = child.stdout.take().context("child stdout")?;
        Ok(ExternalController {
            command: spec.command.clone(),
            child,
            to_child: Some(spawn_writer(stdin)),
            from_child: spawn_reader(stdout),
            timeout: spec.timeout,
            startup: spec.startup,
            answered: false,
            owed: 0,
            faults: ProtocolFaults::default(),
            exited: None,
        })
    }

    /// Faults so far.
    pub fn faults(&self) -> ProtocolFaults {
        self.faults
    }

    /// How the process ended, once it has (`None` while it runs).
    pub fn exited(&self) -> Option<&str> {
        self.exited.as_deref()
    }

    /// The process closed its stdout: wait briefly for its exit status and remember it.
    fn mark_exited(&mut self, read_error: Option<String>) {
        let deadline = Instant::now() + Duration::from_secs(2);
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(st)) => break format!("exited with {st}"),
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(5)),
                Ok(None) => break "closed its stdout but is still running (killed)".to_string(),
                Err(e) => break format!("cannot be waited for: {e}"),
            }
        };
        self.exited = Some(match read_error {
            Some(e) => format!("{status} (reading its stdout: {e})"),
            None => status,
        });
        self.faults.exited += 1;
    }

    /// Ask for the action for `obs`: `Ok` with the answer in `out`, or the fault (NaN in `out`).
    fn ask(&mut self, obs: &[f32], out: &mut [f32]) {
        out.fill(f32::NAN);
        if self.exited.is_some() {
            return;
        }
        let sent = self
            .to_child
            .as_ref()
            .is_some_and(|tx| tx.send(observation_line(obs)).is_ok());
        let allowance = if self.answered {
            self.timeout
        } else {
            self.timeout + self.startup
        };
        let deadline = Instant::now() + allowance;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.from_child.recv_timeout(left) {
                Ok(Msg::Line(_, _)) if self.owed > 0 => {
                    self.owed -= 1; // a late answer to an observation that timed out
                }
                Ok(Msg::Line(line, long)) => {
                    self.answered = true;
                    let verdict = if long {
                        Err(Refused::Malformed)
                    } else {
                        parse_answer(&line, out)
                    };
                    match verdict {
                        Ok(()) => {}
                        Err(Refused::Malformed) => self.faults.malformed += 1,
                        Err(Refused::NonFinite) => self.faults.non_finite += 1,
                    }
                    if verdict.is_err() {
                        out.fill(f32::NAN);
                    }
                    return;
                }
                Ok(Msg::Eof(err)) => {
                    out.fill(f32::NAN);
                    self.mark_exited(err);
                    return;
                }
                Err(RecvTimeoutError::Disconnected) => {
                    out.fill(f32::NAN);
                    self.mark_exited(None);
                    return;
                }
                Err(RecvTimeoutError::Timeout) => {
                    if sent {
                        self.owed += 1;
                    }
                    self.faults.timeout += 1;
                    return;
                }
            }
        }
    }
}

impl Controller for ExternalController {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        self.ask(obs, out);
    }
}

impl HostController for ExternalController {
    fn controller(&mut self) -> &mut dyn Controller {
        self
    }

    fn check(&mut self) -> Result<(), String> {
        match &self.exited {
            Some(how) => Err(format!("controller \"{}\" {how}", self.command)),
            None => Ok(()),
        }
    }

    fn take_protocol_faults(&mut self) -> Option<ProtocolFaults> {
        Some(std::mem::take(&mut self.faults))
    }
}

impl Drop for ExternalController {
    fn drop(&mut self) {
        // Close stdin first (a well-behaved controller sees EOF), then make sure it is gone and
        // reaped. The threads are not joined: a grandchild that holds the pipes open (a wrapper
        // shell's child) must not block the loop; they end with the pipes.
        self.to_child = None;
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh process per episode (see the module docs for why).
pub struct ExternalFactory {
    spec: ExternalSpec,
    current: Option<ExternalController>,
}

impl ExternalFactory {
    /// The factory of `spec`.
    pub fn new(spec: ExternalSpec) -> Self {
        ExternalFactory {
            spec,
            current: None,
        }
    }
}

impl ControllerFactory for ExternalFactory {
    fn name(&self) -> String {
        format!("external \"{}\"", self.spec.command)
    }

    fn episode(
        &mut self,
        _spec: &TaskSpec,
        _seed: u64,
    ) -> anyhow::Result<&mut (dyn HostController + '_)> {
        self.current = None; // kill the last episode's process before the next starts
        Ok(self.current.insert(ExternalController::start(&self.spec)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_split_like_a_shell_without_expansions() {
        assert_eq!(
            split_command(r#"python3 -c 'print("a b")'  x\ y "q\"z" """#).unwrap(),
            vec!["python3", "-c", r#"print("a b")"#, "x y", "q\"z", ""]
        );
        assert_eq!(split_command("  ").unwrap(), Vec::<String>::new());
        assert!(split_command("sh -c 'oops")
            .unwrap_err()
            .contains("unterminated ' quote"));
        assert!(split_command("a\\").unwrap_err().contains("trailing"));
        assert!(ExternalSpec::new(" ", Duration::ZERO, Duration::ZERO)
            .unwrap_err()
            .contains("empty command"));
    }

    #[test]
    fn answers_parse_exactly_and_faults_are_classified() {
        let mut out = [0.0f32; 2];
        assert_eq!(parse_answer(" 0.5 , -1", &mut out), Ok(()));
        assert_eq!(out, [0.5, -1.0]);
        for bad in ["0.5", "0.5,1,2", "", "a,b", "0.5;1", "0.5,"] {
            assert_eq!(
                parse_answer(bad, &mut out),
                Err(Refused::Malformed),
                "{bad:?}"
            );
        }
        for nf in ["nan,0", "0,inf", "1e39,0", "-inf,NaN"] {
            assert_eq!(
                parse_answer(nf, &mut out),
                Err(Refused::NonFinite),
                "{nf:?}"
            );
        }
        assert_eq!(
            observation_line(&[0.1, -0.0, 3.0, 1e-7]),
            "0.1,-0,3,0.0000001\n"
        );
    }
}
