"""The job store the API (service/) and the worker (worker/) share: job folders and their durable records
(jobstore.storage, jobstore.records), the RQ queue and cancel flags (jobstore.queue), a job's inputs as the
solver sees them (jobstore.inputs), sequence chunk bookkeeping (jobstore.sequences) and the deployment's
settings (jobstore.settings). No web code: the worker imports this and the solver, never service/."""
