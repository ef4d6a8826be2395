//! Background jobs: every analysis the app runs beside the live simulation (the explorer's
//! studies and the lambda_max readout) goes through here, with one progress and cancel
//! mechanism. Natively each job is a thread at lower priority; in the browser the page installs
//! hooks ([`WebJobs`]) that run the same [`Study`] in a Web Worker. Either way a job reports
//! [`JobEvent`]s that the app polls once per frame.

use std::collections::HashMap;
use std::sync::Arc;

use panel_flutter_core::analysis::BuiltCase;
use panel_flutter_core::case::{Case, ControllerKind};
use panel_flutter_core::explorer::{Study, StudyKind, StudyProgress, StudyResult};

pub type JobId = u64;

/// Why a job ended without a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JobError {
    /// Superseded by a newer job in its slot, or cancelled by the user.
    #[error("cancelled")]
    Cancelled,
    #[error("{0}")]
    Failed(String),
}

impl From<panel_flutter_core::PanelError> for JobError {
    fn from(e: panel_flutter_core::PanelError) -> JobError {
        match e {
            panel_flutter_core::PanelError::Cancelled => JobError::Cancelled,
            other => JobError::Failed(other.to_string()),
        }
    }
}

/// What a job reports.
#[derive(Debug, Clone, PartialEq)]
pub enum JobEvent {
    Progress {
        id: JobId,
        progress: StudyProgress,
    },
    /// The end: the result, or why there is none.
    Finished {
        id: JobId,
        result: Result<StudyResult, JobError>,
    },
}

/// Starts a job on the page: its id, the study, the case.
pub type StartJob = Box<dyn Fn(JobId, &Study, &Case)>;

/// The page's way of running studies (the web build: one Web Worker per job).
pub struct WebJobs {
    pub start: StartJob,
    /// Stops a job; its `Finished` need not come.
    pub cancel: Box<dyn Fn(JobId)>,
    pub poll: Box<dyn FnMut() -> Vec<JobEvent>>,
}

enum Backend {
    #[cfg(not(target_arch = "wasm32"))]
    Threads {
        sender: std::sync::mpsc::Sender<JobEvent>,
        receiver: std::sync::mpsc::Receiver<JobEvent>,
        cancels: HashMap<JobId, Arc<std::sync::atomic::AtomicBool>>,
    },
    Web(WebJobs),
    /// Nowhere to run them (a web page without the hooks).
    #[cfg_attr(not(target_arch = "wasm32"), allow(dead_code))]
    Unavailable,
}

/// Where the app's jobs live; one job per slot, a new one supersedes (cancels) the old.
pub struct JobRunner {
    backend: Backend,
    next_id: JobId,
    /// Jobs that ended before they started.
    immediate: Vec<JobEvent>,
}

impl Default for JobRunner {
    fn default() -> Self {
        Self::new()
    }
}

impl JobRunner {
    /// Threads natively; nothing on the web until [`JobRunner::set_web`].
    pub fn new() -> JobRunner {
        #[cfg(not(target_arch = "wasm32"))]
        let backend = {
            let (sender, receiver) = std::sync::mpsc::channel();
            Backend::Threads {
                sender,
                receiver,
                cancels: HashMap::new(),
            }
        };
        #[cfg(target_arch = "wasm32")]
        let backend = Backend::Unavailable;
        JobRunner {
            backend,
            next_id: 1,
            immediate: Vec::new(),
        }
    }

    /// A job id no job has: for a result that comes from elsewhere (`Jobs::insert_finished`).
    pub fn reserve_id(&mut self) -> JobId {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    pub fn set_web(&mut self, web: WebJobs) {
        self.backend = Backend::Web(web);
    }

    /// Starts `study` on `case` (on `built`, when the model is already at hand natively).
    pub fn start(&mut self, study: Study, case: &Case, built: Option<Arc<BuiltCase>>) -> JobId {
        let id = self.next_id;
        self.next_id += 1;
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Threads {
                sender, cancels, ..
            } => {
                let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
                cancels.insert(id, cancel.clone());
                let sender = sender.clone();
                let case = case.clone();
                let spawned =
                    std::thread::Builder::new()
                        .name(format!("job-{id}"))
                        .spawn(move || {
                            lower_this_threads_priority();
                            let report = |progress: StudyProgress| {
                                let _ = sender.send(JobEvent::Progress { id, progress });
                            };
                            let control = panel_flutter_core::explorer::StudyControl {
                                cancel: Some(&cancel),
                                report: &report,
                            };
                            let work = || match &built {
                                Some(b) => panel_flutter_core::explorer::run_study_on(
                                    b, &case, &study, &control,
                                ),
                                None => {
                                    panel_flutter_core::explorer::run_study(&case, &study, &control)
                                }
                            };
                            let result = match background_pool() {
                                Some(pool) => pool.install(work),
                                None => work(),
                            };
                            let _ = sender.send(JobEvent::Finished {
                                id,
                                result: result.map_err(JobError::from),
                            });
                        });
                if let Err(e) = spawned {
                    self.finish_now(id, format!("no thread for the job: {e}"));
                }
            }
            Backend::Web(web) => {
                // The page's worker builds the model from the case itself.
                drop(built);
                (web.start)(id, &study, case)
            }
            Backend::Unavailable => {
                self.finish_now(id, "background jobs are not available here".into());
            }
        }
        id
    }

    /// A job that cannot start ends at once, with why.
    fn finish_now(&mut self, id: JobId, why: String) {
        self.immediate.push(JobEvent::Finished {
            id,
            result: Err(JobError::Failed(why)),
        });
    }

    pub fn cancel(&mut self, id: JobId) {
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Threads { cancels, .. } => {
                if let Some(c) = cancels.remove(&id) {
                    c.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
            Backend::Web(web) => (web.cancel)(id),
            Backend::Unavailable => {}
        }
    }

    /// Everything reported since the last call.
    pub fn poll(&mut self) -> Vec<JobEvent> {
        let mut events = std::mem::take(&mut self.immediate);
        events.extend(self.poll_backend());
        events
    }

    fn poll_backend(&mut self) -> Vec<JobEvent> {
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Threads {
                receiver, cancels, ..
            } => {
                let events: Vec<JobEvent> = receiver.try_iter().collect();
                for e in &events {
                    if let JobEvent::Finished { id, .. } = e {
                        cancels.remove(id);
                    }
                }
                events
            }
            Backend::Web(web) => (web.poll)(),
            Backend::Unavailable => Vec::new(),
        }
    }
}

/// The app's job slots: one of each kind runs at a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Slot {
    Study(StudyKind),
    LambdaMax(ControllerKind),
}

impl Slot {
    pub fn of(study: &Study) -> Slot {
        match (study.kind(), study) {
            (Some(kind), _) => Slot::Study(kind),
            (None, Study::LambdaMax { controller }) => Slot::LambdaMax(*controller),
            // Every study but the readout has a kind: this arm is never taken.
            (None, _) => Slot::LambdaMax(ControllerKind::None),
        }
    }
}

/// One slot's job as the app shows it.
#[derive(Debug, Clone)]
pub struct JobState {
    pub id: JobId,
    pub study: Study,
    pub done: usize,
    pub total: usize,
    /// Progress reports received.
    pub reports: usize,
    /// The latest partial result while running, the result once finished.
    pub result: Option<StudyResult>,
    pub error: Option<JobError>,
    pub running: bool,
    pub started: web_time::Instant,
    pub seconds: Option<f64>,
    /// The file the result was read from (File > Open study), when it was not run here.
    pub opened_from: Option<String>,
}

impl JobState {
    /// 0..1 when the total is known.
    pub fn fraction(&self) -> Option<f32> {
        (self.total > 0).then(|| (self.done as f32 / self.total as f32).min(1.0))
    }
}

/// The runner and the state of every slot.
#[derive(Default)]
pub struct Jobs {
    pub runner: JobRunner,
    pub slots: HashMap<Slot, JobState>,
}

impl Jobs {
    /// Starts `study` in its slot, cancelling what ran there.
    pub fn start(&mut self, study: Study, case: &Case, built: Option<Arc<BuiltCase>>) {
        let slot = Slot::of(&study);
        self.cancel(slot);
        let id = self.runner.start(study.clone(), case, built);
        self.slots.insert(
            slot,
            JobState {
                id,
                study,
                done: 0,
                total: 0,
                reports: 0,
                result: None,
                error: None,
                running: true,
                started: web_time::Instant::now(),
                seconds: None,
                opened_from: None,
            },
        );
    }

    /// Shows `result`, computed elsewhere (`panel-flutter study run` or `study merge`, read
    /// from `file`), in its study's slot as a finished job, cancelling what ran there.
    pub fn insert_finished(&mut self, study: Study, result: StudyResult, file: &str) {
        let slot = Slot::of(&study);
        self.cancel(slot);
        let id = self.runner.reserve_id();
        self.slots.insert(
            slot,
            JobState {
                id,
                study,
                done: 1,
                total: 1,
                reports: 0,
                result: Some(result),
                error: None,
                running: false,
                started: web_time::Instant::now(),
                seconds: Some(0.0),
                opened_from: Some(file.to_string()),
            },
        );
    }

    pub fn cancel(&mut self, slot: Slot) {
        if let Some(job) = self.slots.get_mut(&slot) {
            if job.running {
                self.runner.cancel(job.id);
                job.running = false;
                job.error = Some(JobError::Cancelled);
                job.seconds = Some(job.started.elapsed().as_secs_f64());
            }
        }
    }

    pub fn get(&self, slot: Slot) -> Option<&JobState> {
        self.slots.get(&slot)
    }

    pub fn any_running(&self) -> bool {
        self.slots.values().any(|j| j.running)
    }

    /// Applies what the jobs reported; returns the slots that finished this time.
    pub fn pump(&mut self) -> Vec<Slot> {
        let mut finished = Vec::new();
        for event in self.runner.poll() {
            let id = match &event {
                JobEvent::Progress { id, .. } | JobEvent::Finished { id, .. } => *id,
            };
            // Events of superseded or cancelled jobs are dropped.
            let Some((slot, job)) = self.slots.iter_mut().find(|(_, j)| j.id == id && j.running)
            else {
                continue;
            };
            match event {
                JobEvent::Progress { progress, .. } => {
                    job.reports += 1;
                    job.done = progress.done;
                    job.total = progress.total;
                    if progress.partial.is_some() {
                        job.result = progress.partial;
                    }
                }
                JobEvent::Finished { result, .. } => {
                    job.running = false;
                    job.seconds = Some(job.started.elapsed().as_secs_f64());
                    match result {
                        Ok(r) => {
                            job.result = Some(r);
                            job.done = job.total.max(job.done);
                        }
                        Err(e) => job.error = Some(e),
                    }
                    finished.push(*slot);
                }
            }
        }
        finished
    }
}

/// Background analyses share the machine with the UI and, on a PC without a graphics card,
/// with the software rasteriser: their threads run at a lower scheduling priority (nice 10),
/// so the frames keep coming while they work.
#[cfg(not(target_arch = "wasm32"))]
fn lower_this_threads_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: gettid and setpriority take no pointers; on Linux PRIO_PROCESS with a
        // thread id changes that thread's nice value only.
        unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            let _ = libc::setpriority(libc::PRIO_PROCESS, tid, 10);
        }
    }
}

/// The thread pool of the background analyses (their parallel scans), at lower priority;
/// None if it cannot be built (the global pool is used then).
#[cfg(not(target_arch = "wasm32"))]
fn background_pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .thread_name(|i| format!("background-{i}"))
            .start_handler(|_| lower_this_threads_priority())
            .build()
            .ok()
    })
    .as_ref()
}
