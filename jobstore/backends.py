"""The storage a deployment's settings name: job folders on this machine's disk, or an S3 bucket."""
from jobstore.storage import Storage


def open_storage(settings, patient: bool = False) -> Storage:
    """The Storage that ``settings.storage`` names: the local folder storage_dir, or the S3 bucket (then
    storage_dir holds only this machine's staged uploads and scratch copies). ``patient``: a job's (a worker's)
    storage, whose operations wait out an outage of the bucket for storage_retry_s so that the job finishes
    once the store is back; the API's answers at once instead (503 not_ready), as its clients poll again."""
    if settings.storage == "s3":
        from jobstore.s3 import S3Storage  # boto3 is imported only by deployments that use it
        return S3Storage.from_settings(settings, patient)
    return Storage(settings.storage_dir)
